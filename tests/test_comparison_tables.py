"""Tables 5, 6 and A2: rows and run ids, claims on constructed per-episode stats, paper-only lines, RxR blockers,
the RxR leaderboard file and the pipelines' assembly (with a stand-in runner; no training)."""

import json

import numpy as np
import pandas as pd
import pytest

from vlnrepro.config import load_profile
from vlnrepro.experiments import comparison_tables as ct
from vlnrepro.experiments.agent_tables import EXTRA_KEYS, extra_stats_path, read_stats_with_extras
from vlnrepro.experiments.paper import paper_table
from vlnrepro.experiments.table4 import PAPER_ROWS as TABLE4_ROWS
from vlnrepro.training import result_files


def _stats(success, spl=None, escapes=None):
    """Per-episode stats {id: {...}} with every result-file key (ndtw / sdtw follow spl)."""
    success = np.asarray(success, float)
    spl = success if spl is None else np.asarray(spl, float)
    out = {}
    for i, (s, p) in enumerate(zip(success, spl)):
        out[str(i)] = {"steps_taken": 10, "distance_to_goal": 3.0 * (1 - s), "success": float(s), "oracle_success": float(s),
                       "path_length": 10.0, "collisions": 0, "spl": float(p), "ndtw": float(p), "sdtw": float(p) * float(s)}
        if escapes is not None:
            out[str(i)]["escapes"] = int(escapes[i])
    return out


def _win_tie(n=300, seed=0):
    """(base, better, same) success arrays: better is never worse and often better; same is base."""
    rng = np.random.default_rng(seed)
    base = (rng.random(n) < 0.3).astype(float)
    return base, np.maximum(base, (rng.random(n) < 0.4).astype(float)), base.copy()


# ------------------------------------------------------------------------------------------------ rows and run ids
def test_table5_reuses_table4_runs():
    t4 = {r.row: r for r in TABLE4_ROWS}
    assert ct.TABLE5_ROWS == (t4["5"], t4["4"], t4["9"])  # the same Row objects: same run ids, same evaluations
    assert [r.run_id(0) for r in ct.TABLE5_ROWS] == ["r2r-cma-lowlevel-s0", "r2r-cma-predictor-aug-s0", "r2r-vlnbert-predictor-aug-s0"]
    assert set(ct.TABLE5_METHODS.values()) <= set(paper_table("table5")["method"])
    assert ct.TABLE5_SPLITS == ("val_seen", "val_unseen", "test")


def test_table6_and_a2_rows():
    assert [r.run_id(0) for r in ct.TABLE6_ROWS] == ["rxr-cma-lowlevel-s0", "rxr-cma-predictor-aug-s0", "rxr-vlnbert-predictor-aug-s0"]
    assert set(ct.TABLE6_METHODS.values()) == set(paper_table("table6")["method"])
    assert all(not r.trained and r.group == "control" and r.dataset == "rxr" for r in ct.TABLE6_CONTROLS)
    a2 = {r.row: r for r in ct.TABLEA2_ROWS + ct.TABLEA2_CONTROLS}
    t6 = {r.row: r for r in ct.TABLE6_ROWS}
    # without sliding = Table 6's runs; with sliding = the same agent and action space on the sliding RxR body
    assert a2["CMA:noslide"].run_id(0) == t6["cma"].run_id(0) and a2["VLN-BERT:noslide"].run_id(0) == t6["vlnbert"].run_id(0)
    assert a2["CMA:slide"].dataset == ct.SLIDING_DATASET and a2["CMA:slide"].run_id(0) == "rxr-slide-cma-predictor-aug-s0"
    assert {r.actions for r in ct.TABLEA2_ROWS} == {"predictor-aug"}
    assert a2["oracle:noslide"].run_id(0) == ct.TABLE6_CONTROLS[0].run_id(0) == "rxr-oracle-predictor-s0"


# ------------------------------------------------------------------------------------------------ claims
def test_table5_claims_win_held_tie_inconclusive():
    base, win, same = _win_tie()
    test = {"5": _stats(base), "4": _stats(win), "9": _stats(win)}
    claims, missing = ct.table5_claims(test)
    by = {c.id: c for c in claims}
    assert not missing
    assert by["T5.sota"].verdict() == "held" and by["T5.sota"].ci95[0] > 0
    assert by["T5.bert"].verdict() == "inconclusive"  # #9 identical to #4: a tie
    loss = {"5": _stats(win), "4": _stats(base), "9": _stats(win)}
    assert {c.id: c for c in ct.table5_claims(loss)[0]}["T5.sota"].verdict() == "not held"
    assert {c.id: c for c in ct.table5_claims({"4": _stats(base), "9": _stats(win), "5": _stats(base)})[0]}["T5.bert"].verdict() == "held"
    claims, missing = ct.table5_claims({"4": _stats(win), "9": _stats(win)})
    assert [c.id for c in claims] == ["T5.bert"] and missing and missing[0].startswith("T5.sota")


def test_table6_claims():
    base, win, same = _win_tie()
    test = {"vlnce": _stats(base), "cma": _stats(win), "vlnbert": _stats(win)}
    claims, missing = ct.table6_claims(test)
    assert not missing and claims[0].id == "T6.sota" and claims[0].verdict() == "held"
    tie = {"vlnce": _stats(base), "cma": _stats(same), "vlnbert": _stats(win)}
    assert ct.table6_claims(tie)[0][0].verdict() == "inconclusive"
    claims, missing = ct.table6_claims({"cma": _stats(win)})
    assert claims == [] and missing[0].startswith("T6.sota") and "vlnce" in missing[0]


def test_tableA2_claims():
    base, win, same = _win_tie()
    unseen = {"CMA:noslide": _stats(base), "CMA:slide": _stats(win), "VLN-BERT:noslide": _stats(base), "VLN-BERT:slide": _stats(win)}
    claims, missing = ct.tableA2_claims(unseen)
    assert not missing and claims[0].id == "A2.slide" and claims[0].verdict() == "held"
    unseen["VLN-BERT:slide"] = _stats(same)
    assert ct.tableA2_claims(unseen)[0][0].verdict() == "inconclusive"
    claims, missing = ct.tableA2_claims({"CMA:noslide": _stats(base)})
    assert claims == [] and "A2.slide" in missing[0]


# ------------------------------------------------------------------------------------------------ paper-only lines, vs paper
def test_paper_only_rows_and_vs_paper():
    ours = pd.DataFrame({"row": ["5", "4", "9"], "method": ["VLN-CE", "Ours (CMA)", "Ours (VLN-BERT)"], "group": "paper",
                         "test_SR": [20.0, 30.0, 35.0], "test_SPL": [18.0, 25.0, 30.0], "test_episodes": 8})
    paper = paper_table("table5")
    full = ct.add_paper_only(ours, paper, ct.TABLE5_METHODS)
    extra = full[full["group"] == ct.PAPER_ONLY]
    assert list(extra["method"]) == ["LAW", "SASRA", "Waypoint Models"]
    wp = extra[extra["method"] == "Waypoint Models"].iloc[0]
    assert wp["test_SR"] == 32 and wp["test_SPL"] == 30 and np.isnan(extra[extra["method"] == "LAW"].iloc[0]["test_SR"])
    vs = ct.vs_paper(full, paper)
    assert list(vs["method"]) == ["VLN-CE", "Ours (CMA)", "Ours (VLN-BERT)"]  # paper-only lines are not "ours"
    assert vs.loc[1, "test_SR"] == 30.0 and vs.loc[1, "test_SR_paper"] == 38
    # every method of Table 6 is computed: no paper-only line
    t6 = pd.DataFrame({"row": ["vlnce"], "method": ["VLN-CE"], "group": "paper", "test_SR": [1.0]})
    assert len(ct.add_paper_only(t6, paper_table("table6"), ct.TABLE6_METHODS)) == 1


# ------------------------------------------------------------------------------------------------ RxR blockers
def test_rxr_blockers_name_the_missing_pieces():
    prof = load_profile("smoke")
    splits = set(ct.rxr_splits(prof))
    blocked = ct.rxr_blockers(prof, ct.TABLE6_ROWS + ct.TABLE6_CONTROLS + ct.TABLEA2_ROWS, ("val_unseen", "test"))
    assert not any(r.startswith("oracle:") for r in blocked)  # controls need no training
    for r in ("CMA:slide", "VLN-BERT:slide"):
        assert ct.SLIDING_DATASET in blocked[r] and "DATASETS" in blocked[r]
    if "val_seen" not in splits:
        assert all("val_seen" in blocked[r.row] for r in ct.TABLE6_ROWS)
    assert ct.missing_splits(prof, ("val_unseen", "test")) == [s for s in ("val_unseen", "test") if s not in splits]


# ------------------------------------------------------------------------------------------------ RxR leaderboard file
def test_rxr_leaderboard_format():
    preds = {"7": [{"position": [0, 0.1, 2], "heading": 0.0, "stop": False}, {"position": [1.5, 0.1, 2.0], "heading": 1.0, "stop": True}],
             "3": [{"position": [4.0, 0.0, 1.0], "heading": 0.5, "stop": True}]}
    text = ct.rxr_leaderboard_text(preds, {"7": "107", "3": 3})
    lines = text.splitlines()
    assert text.endswith("\n") and len(lines) == 2
    docs = [json.loads(line) for line in lines]
    assert [set(d) for d in docs] == [{"instruction_id", "path"}] * 2
    assert docs[0] == {"instruction_id": 107, "path": [[0.0, 0.1, 2.0], [1.5, 0.1, 2.0]]} and docs[1]["instruction_id"] == 3
    assert all(isinstance(d["instruction_id"], int) and all(len(p) == 3 for p in d["path"]) for d in docs)


# ------------------------------------------------------------------------------------------------ escapes
def test_escape_stats_and_extras_side_file(tmp_path):
    stats = _stats([1, 0, 0, 1], escapes=[0, 3, 1, 0])
    assert ct.escape_stats(stats) == {"escapes": 1.0, "escaped_pct": 50.0}
    assert np.isnan(ct.escape_stats(_stats([1, 0]))["escapes"])
    result_files.write_stats(tmp_path, "val_unseen", stats)  # the result files keep STAT_KEYS only
    assert "escapes" not in result_files.read_stats(tmp_path, "val_unseen")[1]["1"]
    assert "escapes" not in read_stats_with_extras(tmp_path, "val_unseen")["1"]
    extra = extra_stats_path(tmp_path, "val_unseen")
    assert extra.name == "stats_extra_ckpt_val_unseen.json" and "escapes" in EXTRA_KEYS
    extra.write_text(json.dumps({k: {"escapes": v["escapes"]} for k, v in stats.items()}))
    assert read_stats_with_extras(tmp_path, "val_unseen")["1"]["escapes"] == 3


def test_tableA2_table_columns():
    evals = {("CMA:noslide", "val_unseen"): _stats([1, 0, 0, 1], escapes=[0, 2, 0, 0]),
             ("CMA:slide", "val_unseen"): _stats([1, 1, 0, 1], escapes=[0, 0, 0, 0])}
    t = ct.tableA2_table(evals)
    assert list(t["agent"]) == ["CMA", "VLN-BERT", "oracle"] and list(t["group"]) == ["paper", "paper", "control"]
    assert list(ct.tableA2_table(evals, controls=False)["agent"]) == ["CMA", "VLN-BERT"]
    cma = t.iloc[0]
    assert cma["noslide_SR"] == 50.0 and cma["slide_SR"] == 75.0 and cma["noslide_escaped_pct"] == 25.0 and cma["slide_escapes"] == 0
    assert cma["noslide_episodes"] == 4 and t.iloc[1]["slide_episodes"] == 0 and np.isnan(t.iloc[1]["slide_SR"])
    paper = paper_table("tableA2")
    vs = ct.tableA2_vs_paper(t, paper)
    assert vs.loc[0, "slide_SR_paper"] == pytest.approx(31.36) and list(vs["agent"]) == ["CMA", "VLN-BERT"]


# ------------------------------------------------------------------------------------------------ pipelines (stand-in runner)
class _FakeRunner:
    """Stands in for AgentRunner: no training; evaluations from a table of constructed stats."""

    stats: dict = {}
    calls: list = []

    def __init__(self, profile, results_dir, seed=0, progress=True):
        self.timings = {}

    def train(self, row):
        _FakeRunner.calls.append(("train", row.run_id(0)))
        return {}

    def evaluate(self, row, split, observations=None, limit=0, extras=False):
        _FakeRunner.calls.append(("evaluate", row.run_id(0), split))
        return _FakeRunner.stats.get((row.row, split), {})


def test_table5_pipeline_assembles_rows(monkeypatch):
    base, win, _ = _win_tie(60)
    _FakeRunner.stats = {(r, s): _stats(v) for s in ct.TABLE5_SPLITS for r, v in (("5", base), ("4", win), ("9", win))}
    _FakeRunner.calls = []
    monkeypatch.setattr(ct, "AgentRunner", _FakeRunner)
    res = ct.table5("smoke", "unused")
    assert list(res.table["method"]) == ["VLN-CE", "Ours (CMA)", "Ours (VLN-BERT)", "LAW", "SASRA", "Waypoint Models"]
    assert list(res.table["test_episodes"][:3]) == [60, 60, 60]
    assert {c[1] for c in _FakeRunner.calls} == {"r2r-cma-lowlevel-s0", "r2r-cma-predictor-aug-s0", "r2r-vlnbert-predictor-aug-s0"}
    assert {c.id for c in res.claims} == {"T5.sota", "T5.bert"} and not res.not_run
    assert "t5_test_sr_4" in res.figures("t5", ct.TABLE5_SPLITS)


def test_table6_and_a2_pipelines_report_blocked_rows(monkeypatch):
    prof = load_profile("smoke")
    _FakeRunner.stats = {("oracle:predictor", "val_unseen"): _stats(np.ones(4))}
    _FakeRunner.calls = []
    monkeypatch.setattr(ct, "AgentRunner", _FakeRunner)
    blocked = ct.rxr_blockers(prof, ct.TABLE6_ROWS, ct.TABLE6_SPLITS)
    res = ct.table6("smoke", "unused")
    trained_called = {c[1] for c in _FakeRunner.calls} & {r.run_id(0) for r in ct.TABLE6_ROWS}
    assert trained_called == {r.run_id(0) for r in ct.TABLE6_ROWS if r.row not in blocked}  # blocked rows are not attempted
    assert all(any(f"row {r}:" in n for n in res.not_run) for r in blocked)
    assert list(res.table["method"][:3]) == ["VLN-CE", "Ours (CMA)", "Ours (VLN-BERT)"]
    if "test" in ct.missing_splits(prof, ct.TABLE6_SPLITS):
        assert any(n.startswith("T6.sota") for n in res.not_run) and not res.files
    a2 = ct.tableA2("smoke", "unused")
    assert any("A2.slide" in n for n in a2.not_run) and any(ct.SLIDING_DATASET in n for n in a2.not_run)
    assert list(a2.table["agent"]) == ["CMA", "VLN-BERT", "oracle"]
    assert not any("oracle:noslide" in n for n in a2.not_run) and any("oracle:slide" in n for n in a2.not_run)


def test_write_rxr_inference_from_the_run_folder(tmp_path):
    from types import SimpleNamespace

    preds = {"5": [{"position": [0.0, 0.0, 0.0], "heading": 0.0, "stop": False}, {"position": [1.0, 0.0, 0.5], "heading": 0.0, "stop": True}]}
    result_files.write_predictions(tmp_path, "test", preds)
    tasks = [SimpleNamespace(episode=SimpleNamespace(episode_id=5, instruction_extra={"instruction_id": 42}))]
    runner = SimpleNamespace(run_dir=lambda row: tmp_path, world=lambda dataset: SimpleNamespace(tasks=lambda split: tasks))
    path = ct.write_rxr_inference(runner, ct.TABLE6_ROWS[1], "test")
    assert path == tmp_path / "inference_test_rxr.jsonl"
    assert [json.loads(x) for x in path.read_text().splitlines()] == [{"instruction_id": 42, "path": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.5]]}]
