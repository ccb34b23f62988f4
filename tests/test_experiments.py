"""Run cache, atomic result files, paper comparison and claims."""

import json
import math
import os

import pandas as pd
import pytest

from vlnrepro.experiments import (
    Claim,
    RunCache,
    all_of,
    compare,
    evaluate,
    greater,
    less,
    load_results,
    paper_facts,
    paper_table,
    record_claims,
    record_figures,
    spec_hash,
    write_table,
)
from vlnrepro.io_utils import DataError, atomic_write_text, read_json


def test_spec_hash_is_stable_and_order_independent():
    a = {"model": "cma", "lr": 1e-4, "layers": [1, 2], "nested": {"x": 1, "y": 2}}
    b = {"nested": {"y": 2, "x": 1}, "layers": (1, 2), "lr": 1e-4, "model": "cma"}
    assert spec_hash(a) == spec_hash(b)
    assert spec_hash(a) != spec_hash({**a, "lr": 2e-4})
    assert spec_hash({"a": 1}) == "015abd7f5cc57a2d"  # stable across processes and versions


def test_run_cache_runs_once_and_resumes(tmp_path):
    cache = RunCache(tmp_path)
    spec = {"row": 4, "table": 1}
    calls = []

    def run(run_dir):
        calls.append(run_dir)
        assert run_dir.exists()
        return {"SR": 0.5}

    assert cache.get_or_run(spec, run) == {"SR": 0.5}
    assert cache.get_or_run({"table": 1, "row": 4}, run) == {"SR": 0.5}
    assert len(calls) == 1 and cache.has(spec)

    # a run killed mid-way leaves its checkpoint but no result: the rerun resumes from the checkpoint
    spec2 = {"row": 5}
    (cache.run_dir(spec2)).mkdir(parents=True)
    (cache.run_dir(spec2) / "ckpt.txt").write_text("epoch 3")
    resumed = cache.get_or_run(spec2, lambda d: {"resumed_from": (d / "ckpt.txt").read_text()})
    assert resumed == {"resumed_from": "epoch 3"}


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    path = tmp_path / "r.json"
    atomic_write_text(path, "old")

    from vlnrepro.io_utils import atomic_write

    def boom(tmp):
        open(tmp, "w").write("partial")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        atomic_write(path, boom)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_figures_and_claims_merge_per_notebook(tmp_path):
    record_figures(tmp_path, "nb_a", {"x": 1.0, "inf": math.inf})
    record_figures(tmp_path, "nb_b", {"y": 2})
    record_figures(tmp_path, "nb_a", {"x": 3.0})
    figs = load_results(tmp_path, "figures.json")
    assert figs == {"nb_a": {"x": 3.0}, "nb_b": {"y": 2}}
    rows = record_claims(tmp_path, "nb_a", [greater("a beats b", 2.0, 1.0), less("c below d", 3.0, 1.0)])
    assert [r["held"] for r in rows] == [True, False]
    assert json.loads((tmp_path / "claims.json").read_text())["nb_a"][1]["margin"] == -2.0


def test_read_json_names_corrupt_file(tmp_path):
    bad = tmp_path / "claims.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="claims.json"):
        read_json(bad)


def test_write_table_csv_and_markdown(tmp_path):
    df = pd.DataFrame({"model": ["a", "b"], "SR": [41.5, 39.25]})
    csv_path, md_path = write_table(df, tmp_path, "t")
    assert pd.read_csv(csv_path).equals(df)
    md = md_path.read_text().splitlines()
    assert md[0] == "| model | SR |" and md[2] == "| a | 41.50 |"


def test_paper_tables_are_in_the_repo():
    t3 = paper_table("table3")
    assert list(t3["model"]) == ["Baseline (no Transformer)", "U-Net", "Ours (Transformer)"]
    assert paper_facts()["mp3d_graph_nodes_90_envs"] == 10559
    with pytest.raises(DataError, match="table99"):
        paper_table("table99")


def test_compare_side_by_side_with_delta():
    ours = pd.DataFrame({"row": [1, 2], "SR": [40.0, 30.0]})
    paper = pd.DataFrame({"row": [1, 2], "SR": [41.48, 46.31], "extra": [0, 0]})
    out = compare(ours, paper, on="row", metrics=["SR"])
    assert list(out.columns) == ["row", "SR ours", "SR paper", "SR Δ"]
    assert out["SR Δ"].round(2).tolist() == [-1.48, -16.31]


def test_claim_helpers():
    c = all_of("both", [greater("x", 2, 1), greater("y", 1, 3)])
    assert not c.held and c.margin == -2
    assert all_of("ok", [greater("x", 2, 1)]).held
    bad = evaluate({"broken": lambda: 1 / 0, "fine": lambda: greater("fine", 1, 0)})
    assert [c.held for c in bad] == [False, True] and "ZeroDivisionError" in bad[0].detail
    assert Claim("n", True, 0.1).verdict() == "held"


def test_verdict_table_collects_all_notebooks(tmp_path):
    from vlnrepro.experiments import verdict_table

    record_claims(tmp_path, "nb2", [greater("b", 1, 2)])
    record_claims(tmp_path, "nb1", [greater("a", 2, 1), greater("c", 3, 1)])
    t = verdict_table(load_results(tmp_path))
    assert t["notebook"].tolist() == ["nb1", "nb1", "nb2"]
    assert t["held"].tolist() == [True, True, False]
    assert verdict_table({}).empty


def test_markdown_cells_escape_pipes_so_every_row_keeps_its_columns() -> None:
    import pandas as pd

    from vlnrepro.experiments.results import to_markdown

    df = pd.DataFrame({"claim": ["|SR #2 - SR #1| within 5", "already \\| escaped", "two\nlines"], "margin": [1.0, 2.0, 3.0]})
    lines = to_markdown(df).splitlines()
    split = lambda line: [c for c in __import__("re").split(r"(?<!\\)\|", line)][1:-1]  # noqa: E731
    assert all(len(split(line)) == 2 for line in lines)
    assert "\\|SR #2 - SR #1\\|" in lines[2] and "already \\| escaped" in lines[3] and "two lines" in lines[4]


def test_claims_not_run_lists_expected_ids_without_an_answer_and_counts_them() -> None:
    from vlnrepro.experiments import PAPER_CLAIMS, claims_not_run, verdict_counts, verdict_table

    claims = {"01_table1_high_level_actions": [{"id": "T1.close", "name": "T1.close", "held": False, "margin": -1.0,
                                                "verdict": "not held"}],
              "04_table4_graph_vs_predictor": [{"id": "S.random.4", "name": "S.random.4", "held": True, "margin": 2.0,
                                                "verdict": "held"}]}
    missing = claims_not_run(claims)
    assert "T1.close" not in set(missing["id"]) and "S.random" not in set(missing["id"])  # S.random.4 answers S.random
    assert {"T1.select", "T1.time", "T6.sota", "A2.slide"} <= set(missing["id"])
    assert len(missing) == len(PAPER_CLAIMS) - 2 and set(missing["verdict"]) == {"not run"}
    assert dict(zip(missing["id"], missing["notebook"]))["T2.time"] == "02_table2_fixed_forward_distance"
    counts = verdict_counts(verdict_table(claims), missing).set_index("notebook")
    assert counts.loc["all", "claims"] == 2 and counts.loc["all", "not run"] == len(PAPER_CLAIMS) - 2
    assert counts.loc["01_table1_high_level_actions", "not run"] == 2 and counts.loc["01_table1_high_level_actions", "not held"] == 1
    assert list(verdict_counts(verdict_table(claims)).columns) == ["notebook", "held", "not held", "inconclusive", "claims"]
    assert claims_not_run({}, {"X.1": ("nb", "text")})["id"].tolist() == ["X.1"]


def test_not_run_notes_are_recorded_and_explain_the_missing_claims(tmp_path) -> None:
    from vlnrepro.experiments import NOT_RUN_FILE, claims_not_run, load_results

    notes = ["T4.graph (needs rows 10; judged without them: SPL #1 > #5: held (+3.000 [+1.000, +5.000]))",
             "S.random.10 (needs rows 10)", "row 10: not trained", "S.random.4 (needs rows random:predictor)"]
    record_claims(tmp_path, "04_table4_graph_vs_predictor", [greater("S.random.4: beats random", 2.0, 1.0)], notes)
    record_claims(tmp_path, "05_table5_r2r_ce_comparison", [])  # no not_run given: nothing written for it
    recorded = load_results(tmp_path, NOT_RUN_FILE)
    assert recorded == {"04_table4_graph_vs_predictor": [notes[0], notes[1], notes[3]]}  # claim notes only
    claims = load_results(tmp_path)
    claims["04_table4_graph_vs_predictor"][0]["id"] = "S.random.4"
    expected = {"T4.graph": ("04_table4_graph_vs_predictor", "graph beats low-level"),
                "S.random": ("04_table4_graph_vs_predictor", "every agent beats random")}
    missing = claims_not_run(claims, expected, recorded)
    assert list(missing.columns) == ["notebook", "id", "claim", "verdict", "why"]
    why = dict(zip(missing["id"], missing["why"]))
    assert why["T4.graph"].startswith("needs rows 10; judged without them: SPL #1 > #5: held")
    assert why["S.random.10"] == "needs rows 10"  # S.random.4 answers S.random, S.random.10 is still missing
    assert dict(zip(missing["id"], missing["claim"]))["S.random.10"] == "every agent beats random"
    assert "S.random.4" not in why  # answered in claims.json: a stale note is not listed
    record_claims(tmp_path, "04_table4_graph_vs_predictor", [], [])  # rerun with every row: its notes are cleared
    assert load_results(tmp_path, NOT_RUN_FILE) == {"04_table4_graph_vs_predictor": []}
