"""Agent table rows, paired-bootstrap claims over episodes, and Table 4's claim wiring on constructed evaluations."""

import numpy as np
import pytest

from vlnrepro.experiments.agent_tables import (ORACLE_SR, Row, agent_table, beats_spec, better, better_part, claims_of_rows, contrast,
                                              oracle_spec, paired, parts_spec, row_metrics, within)
from vlnrepro.experiments.table4 import ALL_ROWS, PAPER_ROWS, exact_rows, select_rows, table4_claims


def _stats(success, spl=None, ne=None):
    """Per-episode stats {id: {...}} from arrays."""
    spl = success if spl is None else spl
    ne = np.zeros(len(success)) if ne is None else ne
    return {str(i): {"success": float(s), "spl": float(p), "distance_to_goal": float(n), "path_length": 10.0, "ndtw": 0.5,
                     "oracle_success": float(s), "sdtw": 0.0} for i, (s, p, n) in enumerate(zip(success, spl, ne))}


def test_row_names_and_split_names():
    r = Row("2", "cma", "graph", "predictor")
    assert r.run_id(0) == "r2r-cma-graph-s0" and r.trained and r.evaluated_actions == "predictor"
    assert r.split_name("val_unseen") == "val_unseen_predictor"
    assert r.split_name("val_unseen", "exact") == "val_unseen_predictor_exact"
    assert Row("4", "cma", "predictor-aug").split_name("val_seen", "lattice") == "val_seen"
    assert Row("c", "cma", "predictor-aug", variant="no-language").run_id(1) == "r2r-cma-predictor-aug-no-language-s1"
    assert not Row("o", "oracle", "graph").trained


def test_table4_rows_match_the_paper():
    assert [r.row for r in PAPER_ROWS] == [str(i) for i in range(1, 11)]
    assert [(r.actions, r.evaluated_actions) for r in PAPER_ROWS[:5]] == [
        ("graph", "graph"), ("graph", "predictor"), ("predictor", "predictor"), ("predictor-aug", "predictor-aug"), ("lowlevel", "lowlevel")]
    assert {r.agent for r in PAPER_ROWS[5:]} == {"vlnbert"}
    assert select_rows(["4", "oracle:graph"]) == tuple(r for r in ALL_ROWS if r.row in ("4", "oracle:graph"))
    with pytest.raises(ValueError, match="known rows"):
        select_rows(["11"])


def test_exact_vs_lattice_covers_each_kind_of_evaluation_once():
    assert [r.row for r in exact_rows(ALL_ROWS)] == ["1", "2", "5"]  # graph nodes, predicted waypoints, low-level steps
    assert [r.row for r in exact_rows(select_rows(["4", "9", "10", "oracle:lowlevel", "no-language:cma"]))] == ["4", "10"]
    assert exact_rows(select_rows(["oracle:graph", "random:lowlevel"])) == []  # controls are never compared


def test_paired_bootstrap_win_loss_tie():
    rng = np.random.default_rng(0)
    base = (rng.random(400) < 0.3).astype(float)
    win = np.maximum(base, (rng.random(400) < 0.4).astype(float))  # never worse, often better
    evals = {"a": _stats(base), "b": _stats(win), "c": _stats(base)}
    assert better(evals, "b", "a", "SR").verdict() == "held"
    assert better(evals, "a", "b", "SR").verdict() == "not held"
    assert better(evals, "c", "a", "SR").verdict() == "inconclusive"  # identical: interval [0, 0] is not above zero
    iv = paired(evals["a"], evals["b"], "SR")
    assert iv.estimate == pytest.approx(100 * (win.mean() - base.mean())) and iv.lo <= iv.estimate <= iv.hi
    # only shared episodes are paired
    part = {k: v for k, v in evals["b"].items() if int(k) < 100}
    assert paired(evals["a"], part, "SR").n_units == 100


def test_offset_and_contrast():
    evals = {"x": _stats(np.ones(50), spl=np.full(50, 0.40)), "y": _stats(np.ones(50), spl=np.full(50, 0.405))}
    assert better(evals, "x", "y", "SPL", offset=-1.0).verdict() == "held"  # 40.0 >= 40.5 - 1
    assert better(evals, "x", "y", "SPL").verdict() == "not held"
    four = {k: _stats(np.ones(20), spl=np.full(20, v)) for k, v in {"9": 0.5, "10": 0.2, "4": 0.4, "5": 0.3}.items()}
    assert contrast(four, {"9": 1, "10": -1, "4": -1, "5": 1}, "SPL").estimate == pytest.approx(20.0)


def test_closeness_claim():
    rng = np.random.default_rng(1)
    a = (rng.random(600) < 0.5).astype(float)
    b = a.copy()
    flip = rng.choice(600, 6, replace=False)
    b[flip] = 1 - b[flip]
    evals = {"1": _stats(a), "2": _stats(b), "3": _stats(np.zeros(600))}
    assert within("close", evals, "1", "2", "SR", 5.0).verdict() == "held"
    assert within("far", evals, "1", "3", "SR", 5.0).verdict() == "not held"
    # ci95 is the interval of the margin (tolerance - |difference|): it holds the margin, and its sign is the verdict
    for other, tol in (("2", 5.0), ("3", 5.0), ("3", 50.0), ("2", 1.0)):
        c = within("c", evals, "1", other, "SR", tol)
        lo, hi = c.ci95
        assert lo <= c.margin <= hi
        assert c.verdict() == ("held" if lo > 0 else "not held" if hi < 0 else "inconclusive")


def test_table4_claims_skip_missing_rows():
    good, bad = (np.arange(300) % 2 == 0).astype(float), np.zeros(300)
    evals = {"4": _stats(good), "no-language:cma": _stats(bad), "random:predictor": _stats(bad),
             "oracle:predictor": _stats(np.ones(300))}
    claims, missing = table4_claims(evals)
    by_id = {c.id: c for c in claims}
    assert by_id["S.language.cma"].verdict() == "held"
    assert by_id["S.random.4"].verdict() == "held"
    assert by_id["S.oracle.predictor"].verdict() == "held"
    assert by_id["S.random.no-language:cma"].verdict() == "inconclusive"  # both zero: no difference
    assert any(m.startswith("T4.graph") for m in missing) and "T4.aug" not in by_id
    assert all(c.record()["ci95"] is not None for c in claims)


def test_agent_table_columns():
    rows = (Row("4", "cma", "predictor-aug", label="CMA"), Row("oracle:graph", "oracle", "graph", group="control"))
    evals = {("4", "val_unseen"): _stats(np.array([1, 0, 1, 1])), ("oracle:graph", "val_unseen"): _stats(np.ones(3))}
    t = agent_table(rows, evals, ("val_seen", "val_unseen"), ("SR", "SPL", "NE"))
    assert list(t["unseen_episodes"]) == [4, 3] and list(t["seen_episodes"]) == [0, 0]
    assert t.loc[0, "unseen_SR"] == pytest.approx(75.0) and np.isnan(t.loc[0, "seen_SR"])
    assert row_metrics(evals[("4", "val_unseen")], ["NE"])["NE"] == 0.0


def test_predictor_weights_digest_follows_the_weights_not_the_object():
    import torch
    from types import SimpleNamespace

    from vlnrepro.experiments.agent_tables import predictor_weights_digest

    torch.manual_seed(0)
    a = torch.nn.Linear(4, 3)
    b = torch.nn.Linear(4, 3)
    b.load_state_dict(a.state_dict())
    wrapped = SimpleNamespace(predictor=SimpleNamespace(model=b))  # as World.predictor() wraps it (MemoizedPredictor)
    assert predictor_weights_digest(SimpleNamespace(model=a)) == predictor_weights_digest(wrapped)
    assert len(predictor_weights_digest(wrapped)) == 16
    with torch.no_grad():
        b.bias[0] += 1e-6
    assert predictor_weights_digest(SimpleNamespace(model=a)) != predictor_weights_digest(wrapped)
    assert predictor_weights_digest(object()) == ""  # a stand-in without a network


def test_claim_specs_built_in_a_loop_keep_their_own_rows_and_list_missing_ones():
    rng = np.random.default_rng(3)
    evals = {"a": _stats(rng.random(200) < 0.6), "b": _stats(rng.random(200) < 0.6), "low": _stats(np.zeros(200)),
             "oracle": _stats(np.r_[np.ones(180), np.zeros(20)])}  # 90% < ORACLE_SR
    specs = [beats_spec(f"S.random.{w}", "beats random", evals, w, "low") for w in ("a", "b", "missing")]
    specs.append(oracle_spec("S.oracle.x", "oracle", evals, "oracle"))
    claims, missing = claims_of_rows(specs, {k for k, v in evals.items() if v})
    assert [c.id for c in claims] == ["S.random.a", "S.random.b", "S.oracle.x"]
    assert [c.detail.split(":")[0] for c in claims[:2]] == ["SR #a > #low", "SR #b > #low"]  # no late binding to the last row
    assert claims[2].verdict() == "not held" and f"SR > {ORACLE_SR:g}" in claims[2].detail
    assert missing == ["S.random.missing (needs rows missing)"]


def test_a_claim_missing_a_row_shows_its_other_halves_judged_but_no_verdict():
    rng = np.random.default_rng(4)
    good, bad = (rng.random(300) < 0.6).astype(float), (rng.random(300) < 0.2).astype(float)
    evals = {"1": _stats(good), "5": _stats(bad), "6": _stats(good), "4": _stats(good), "9": _stats(good)}
    claims, missing = table4_claims(evals)
    assert not {"T4.graph", "T4.gap"} & {c.id for c in claims}  # row 10 is missing: no verdict
    graph = next(m for m in missing if m.startswith("T4.graph "))
    assert graph.startswith("T4.graph (needs rows 10; judged without them: SPL #1 > #5: held (")
    assert "#6 > #10" not in graph
    gap = next(m for m in missing if m.startswith("T4.gap "))
    assert "SPL #4 > #5: held" in gap and "#9 > #10" not in gap and "(#9 - #10)" not in gap  # the contrast needs row 10
    evals["10"] = _stats(bad)
    claims, missing = table4_claims(evals)
    full = {c.id: c for c in claims}["T4.graph"]
    assert full.verdict() == "held" and "SPL #6 > #10: held" in full.detail and not any(m.startswith("T4.graph") for m in missing)
    only_b = beats_spec("S.x", "x", evals, "1", "absent")
    assert claims_of_rows([only_b], set(evals))[1] == ["S.x (needs rows absent)"]  # a spec without Parts: rows only
    with pytest.raises(ValueError, match="T.x"):
        parts_spec("T.x", "x", [better_part(evals, "1", "5", "SR")], rows=["1", "6"])
