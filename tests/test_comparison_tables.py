"""Tables 5, 6 and A2: rows and run ids, claims on constructed per-episode stats, paper-only lines, RxR profile gaps,
the RxR leaderboard file and the pipelines' assembly (with a stand-in runner; no training)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlnrepro.config import load_profile
from vlnrepro.experiments import comparison_tables as ct
from vlnrepro.experiments.agent_tables import EXTRA_KEYS, Row, extra_stats_path, read_stats_with_extras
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
    assert all(r.group == "control" and r.dataset == "rxr" for r in ct.TABLE6_CONTROLS)
    # the controls are untrained oracle / random agents, except the no-language variants of the predictor-aug rows
    assert [r.run_id(0) for r in ct.TABLE6_CONTROLS if r.trained] == ["rxr-cma-predictor-aug-no-language-s0",
                                                                      "rxr-vlnbert-predictor-aug-no-language-s0"]
    assert all(r.variant == "no-language" and r.actions == "predictor-aug" for r in ct.TABLE6_LANGUAGE)
    a2 = {r.row: r for r in ct.TABLEA2_ROWS + ct.TABLEA2_CONTROLS}
    t6 = {r.row: r for r in ct.TABLE6_ROWS}
    # without sliding = Table 6's runs; with sliding = the same agent and action space, RxR with the sliding variant
    assert a2["CMA:noslide"].run_id(0) == t6["cma"].run_id(0) and a2["VLN-BERT:noslide"].run_id(0) == t6["vlnbert"].run_id(0)
    assert a2["CMA:noslide"] == Row("CMA:noslide", "cma", "predictor-aug", dataset="rxr", label="CMA")
    assert a2["CMA:noslide"].sliding is None and a2["CMA:slide"].sliding is True
    assert {r.dataset for r in a2.values()} == {"rxr"} and {r.actions for r in ct.TABLEA2_ROWS} == {"predictor-aug"}
    assert a2["CMA:slide"].variant == "sliding" and a2["CMA:slide"].run_id(0) == "rxr-cma-predictor-aug-sliding-s0"
    assert a2["VLN-BERT:slide"].run_id(0) == "rxr-vlnbert-predictor-aug-sliding-s0"
    assert a2["oracle:noslide"].run_id(0) == ct.TABLE6_CONTROLS[0].run_id(0) == "rxr-oracle-predictor-s0"
    assert a2["oracle:slide"].run_id(0) == "rxr-oracle-predictor-sliding-s0" and not a2["oracle:slide"].trained
    assert not hasattr(ct, "SLIDING_DATASET")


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


def test_table6_sanity_claims_on_rxr_val_unseen():
    base, win, _ = _win_tie()
    unseen = {"vlnce": _stats(win), "cma": _stats(win), "vlnbert": _stats(base), "random:predictor": _stats(base),
              "random:lowlevel": _stats(np.zeros(300)), "oracle:predictor": _stats(np.ones(300)),
              "oracle:lowlevel": _stats(np.r_[np.ones(200), np.zeros(100)]),
              "no-language:cma": _stats(base), "no-language:vlnbert": _stats(win)}
    claims, missing = ct.table6_sanity_claims(unseen)
    got = {c.id: c.verdict() for c in claims}
    assert not missing
    assert got == {"S.random.rxr:vlnce": "held", "S.random.rxr:cma": "held", "S.random.rxr:vlnbert": "inconclusive",
                   "S.oracle.rxr:predictor": "held", "S.oracle.rxr:lowlevel": "not held",
                   # the CMA beats its blind variant; a VLN-BERT worse than its blind variant is "not held"
                   "S.language.rxr:cma": "held", "S.language.rxr:vlnbert": "not held"}
    claims, missing = ct.table6_sanity_claims({"cma": _stats(win)})
    assert claims == [] and any(m.startswith("S.random.rxr:cma") and "random:predictor" in m for m in missing)
    assert any(m.startswith("S.language.rxr:cma") and "no-language:cma" in m for m in missing)
    assert {r.row for r in ct.TABLE6_CONTROLS} == {"oracle:predictor", "oracle:lowlevel", "random:predictor", "random:lowlevel",
                                                   "no-language:cma", "no-language:vlnbert"}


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


# ------------------------------------------------------------------------------------------------ RxR profile gaps
def test_rxr_benchmark_feeds_every_row_on_smoke():
    prof = load_profile("smoke")
    assert set(ct.rxr_splits(prof)) == {"train", "val_seen", "val_unseen", "test"}
    rows = ct.TABLE6_ROWS + ct.TABLE6_CONTROLS + ct.TABLEA2_ROWS + ct.TABLEA2_CONTROLS
    assert ct.rxr_blockers(prof, rows, ct.TABLE6_SPLITS) == {} and ct.rxr_blockers(prof, rows, ("val_unseen",)) == {}
    assert ct.missing_splits(prof, ct.TABLE6_SPLITS) == []


def test_rxr_blockers_report_a_profile_without_rxr_episodes():
    from dataclasses import replace

    prof = load_profile("smoke")
    empty = replace(prof, episodes=replace(prof.episodes, rxr_train=0))
    blocked = ct.rxr_blockers(empty, ct.TABLE6_ROWS + ct.TABLE6_CONTROLS, ct.TABLE6_SPLITS)
    # oracle / random controls need no training; the no-language controls are trained
    assert set(blocked) == {r.row for r in ct.TABLE6_ROWS + ct.TABLE6_LANGUAGE}
    assert all("train" in why and "smoke" in why for why in blocked.values())
    none = replace(prof, episodes=replace(prof.episodes, rxr_train=0, rxr_val_unseen=0))
    assert ct.rxr_splits(none) == ()
    blocked = ct.rxr_blockers(none, ct.TABLEA2_CONTROLS, ("val_unseen",))
    assert set(blocked) == {"oracle:noslide", "oracle:slide"} and "val_unseen" in blocked["oracle:slide"]
    assert ct.missing_splits(none, ct.TABLE6_SPLITS) == ["val_unseen", "test"]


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
        self.profile = load_profile(profile) if isinstance(profile, str) else profile
        self.results_dir = results_dir
        self.runs_dir = Path(results_dir) / "runs"

    def run_dir(self, row):
        return Path(self.results_dir) / "runs" / row.run_id(0)  # no evaluations.json there: no exports recorded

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
    monkeypatch.setattr(ct, "write_inference", lambda runner, row, split, fmt: f"{row.run_id(0)}/inference_{split}_{fmt}.json")
    res = ct.table5("smoke", "unused")
    assert list(res.table["method"]) == ["VLN-CE", "Ours (CMA)", "Ours (VLN-BERT)", "LAW", "SASRA", "Waypoint Models"]
    assert list(res.table["test_episodes"][:3]) == [60, 60, 60]
    assert {c[1] for c in _FakeRunner.calls} == {"r2r-cma-lowlevel-s0", "r2r-cma-predictor-aug-s0", "r2r-vlnbert-predictor-aug-s0"}
    assert {c.id for c in res.claims} == {"T5.sota", "T5.bert"} and not res.not_run
    assert "t5_test_sr_4" in res.figures("t5", ct.TABLE5_SPLITS)
    assert res.files == {r: f"{run}/inference_test_r2r.json" for r, run in (("5", "r2r-cma-lowlevel-s0"), ("4", "r2r-cma-predictor-aug-s0"),
                                                                              ("9", "r2r-vlnbert-predictor-aug-s0"))}
    # a subset of the rows (the notebook's `rows`): only those run; the claims that need the others are listed
    _FakeRunner.calls = []
    part = ct.table5("smoke", "unused", rows=["4"])
    assert {c[1] for c in _FakeRunner.calls} == {"r2r-cma-predictor-aug-s0"} and set(part.files) == {"4"}
    assert list(part.table["method"]) == ["Ours (CMA)", "LAW", "SASRA", "Waypoint Models"] and not part.claims
    assert sorted(m.split(" ")[0] for m in part.not_run) == ["T5.bert", "T5.sota"]
    with pytest.raises(ValueError, match="Table 5 rows"):
        ct.table5("smoke", "unused", rows=["1"])


def test_table6_and_a2_pipelines_run_every_rxr_row(monkeypatch):
    base, win, _ = _win_tie(40)
    _FakeRunner.stats = {(r, s): _stats(v) for s in ct.TABLE6_SPLITS for r, v in (("vlnce", base), ("cma", win), ("vlnbert", win))}
    _FakeRunner.stats |= {(f"{a}:{m}", "val_unseen"): _stats(v, escapes=np.zeros(len(v), int))
                          for a, _ in ct.TABLEA2_AGENTS for m, v in (("noslide", base), ("slide", win))}
    _FakeRunner.stats[("oracle:predictor", "val_unseen")] = _stats(np.ones(4))
    _FakeRunner.calls = []
    monkeypatch.setattr(ct, "AgentRunner", _FakeRunner)
    monkeypatch.setattr(ct, "write_rxr_inference", lambda runner, row, split: f"{row.run_id(0)}/inference_{split}_rxr.jsonl")
    ended = []  # (rows with a val-unseen evaluation handed to endings_table, split)
    monkeypatch.setattr(ct, "endings_table", lambda runner, rows, evals, split: ended.append(
        ({r.row for r in rows if evals.get((r.row, split))}, split)) or pd.DataFrame([{"row": "cma", "failures": 4, "decision cap %": 50.0,
                                                                                        "no candidate %": 25.0, "chosen STOP %": 25.0}]))
    res = ct.table6("smoke", "unused")
    assert ended == [({"vlnce", "cma", "vlnbert", "oracle:predictor"}, "val_unseen")]
    assert res.figures("t6", ct.TABLE6_SPLITS)["t6_unseen_fail_empty_pct_cma"] == 25.0
    called = {c[1] for c in _FakeRunner.calls}
    assert {r.run_id(0) for r in ct.TABLE6_ROWS + ct.TABLE6_CONTROLS} <= called
    assert {(c[1], c[2]) for c in _FakeRunner.calls if c[0] == "evaluate"} >= {(r.run_id(0), s) for r in ct.TABLE6_ROWS for s in ct.TABLE6_SPLITS}
    assert list(res.table["method"][:3]) == ["VLN-CE", "Ours (CMA)", "Ours (VLN-BERT)"]
    assert list(res.table["test_episodes"][:3]) == [40, 40, 40]
    assert [c.id for c in res.claims][:2] == ["T6.sota", "S.oracle.rxr:predictor"] and res.claims[0].verdict() == "held"
    # the fake runner has no random rows and no low-level oracle: those sanity claims are listed as not run, nothing else
    assert sorted(m.split(" ")[0] for m in res.not_run) == ["S.language.rxr:cma", "S.language.rxr:vlnbert", "S.oracle.rxr:lowlevel",
                                                            "S.random.rxr:cma", "S.random.rxr:vlnbert", "S.random.rxr:vlnce"]
    assert set(res.files) == {"vlnce", "cma", "vlnbert"} and res.files["cma"].endswith("inference_test_rxr.jsonl")
    _FakeRunner.calls = []
    a2 = ct.tableA2("smoke", "unused")
    assert ended[-1] == ({r.row for r in ct.TABLEA2_ROWS}, "val_unseen") and len(a2.endings) == 1
    assert {c[1] for c in _FakeRunner.calls} == {r.run_id(0) for r in ct.TABLEA2_ROWS + ct.TABLEA2_CONTROLS}
    assert "rxr-cma-predictor-aug-sliding-s0" in {c[1] for c in _FakeRunner.calls}
    assert list(a2.table["agent"]) == ["CMA", "VLN-BERT", "oracle"] and not a2.not_run
    assert [c.id for c in a2.claims] == ["A2.slide"] and a2.claims[0].verdict() == "held"
    assert a2.table.iloc[0]["slide_episodes"] == 40 and a2.table.iloc[0]["slide_escapes"] == 0
    _FakeRunner.calls = []
    part = ct.table6("smoke", "unused", rows=["cma", "oracle:predictor"])
    assert {c[1] for c in _FakeRunner.calls} == {"rxr-cma-predictor-aug-s0", "rxr-oracle-predictor-s0"}
    assert set(part.files) == {"cma"} and part.not_run[0].startswith("T6.sota")
    assert [c.id for c in part.claims] == ["S.oracle.rxr:predictor"]  # the one sanity claim its rows can judge
    _FakeRunner.calls = []
    part = ct.tableA2("smoke", "unused", rows=["CMA:noslide", "CMA:slide"])
    assert {c[1] for c in _FakeRunner.calls} == {"rxr-cma-predictor-aug-s0", "rxr-cma-predictor-aug-sliding-s0"}
    assert not part.claims and part.not_run[0].startswith("A2.slide")


def test_a2_slide_says_when_its_rows_used_different_predictor_exports(tmp_path):
    runner = ct.AgentRunner(load_profile("smoke"), tmp_path, 0, False)
    rows = {r.row: r for r in ct.TABLEA2_ROWS}
    for row, digest in (("CMA:noslide", "a2dbd8f0810d1ede"), ("CMA:slide", "708e479270e7c894"),
                        ("VLN-BERT:noslide", "a2dbd8f0810d1ede"), ("VLN-BERT:slide", "a2dbd8f0810d1ede")):
        folder = runner.run_dir(rows[row])
        folder.mkdir(parents=True)
        (folder / "evaluations.json").write_text(json.dumps({"val_unseen": {"key": "k", "predictor_weights": digest},
                                                             "test": {"key": "k", "predictor_weights": "ffff"}}))
    exports = ct.predictor_exports(runner, list(rows.values()), "val_unseen")
    assert exports == {"CMA:noslide": "a2dbd8f0810d1ede", "CMA:slide": "708e479270e7c894",
                       "VLN-BERT:noslide": "a2dbd8f0810d1ede", "VLN-BERT:slide": "a2dbd8f0810d1ede"}
    assert ct.predictor_exports(runner, [ct.TABLEA2_CONTROLS[0]], "val_unseen") == {}  # no evaluations.json: nothing
    base, win, _ = _win_tie()
    claims, _ = ct.tableA2_claims({"CMA:noslide": _stats(base), "CMA:slide": _stats(win),
                                   "VLN-BERT:noslide": _stats(base), "VLN-BERT:slide": _stats(win)})
    noted = ct.note_mixed_exports(claims, exports, ct.A2_PAIRS)
    assert noted[0].verdict() == claims[0].verdict() == "held"  # the verdict is left as computed
    assert noted[0].detail.startswith(claims[0].detail) and "CMA:slide 708e479270e7c894 vs CMA:noslide a2dbd8f0810d1ede" in noted[0].detail
    assert "VLN-BERT" not in noted[0].detail[len(claims[0].detail):]  # that pair shares its export
    same = {r: "a2dbd8f0810d1ede" for r in exports}
    assert ct.note_mixed_exports(claims, same, ct.A2_PAIRS) == claims
    # Table 6: the no-language and random controls are compared with the trained rows on val_unseen
    assert ct.T6_PAIRS["S.language.rxr:cma"] == (("cma", "no-language:cma"),)
    assert ct.T6_PAIRS["S.random.rxr:cma"] == (("cma", "random:predictor"),)
    assert set(ct.T6_PAIRS) == {f"S.language.rxr:{w}" for w in ct.TABLE6_LANGUAGE_OF} | {f"S.random.rxr:{r.row}" for r in ct.TABLE6_ROWS}


def test_table6_seed_check_reads_other_seeds_into_s_language(monkeypatch, tmp_path):
    base, win, _ = _win_tie(40)
    _FakeRunner.stats = {("cma", "val_unseen"): _stats(win), ("no-language:cma", "val_unseen"): _stats(base)}
    _FakeRunner.calls = []
    monkeypatch.setattr(ct, "AgentRunner", _FakeRunner)
    monkeypatch.setattr(ct, "endings_table", lambda runner, rows, evals, split: pd.DataFrame())
    lang, blind = ct.T6_LANGUAGE_ROWS["S.language.rxr:cma"]
    assert (lang.row, blind.row) == ("cma", "no-language:cma")
    for k in (0, 1):  # what the table's evaluation (seed 0) and `evaluate --run` (seed 1) leave in the run folders
        for row, v in ((lang, win), (blind, base)):
            result_files.write_stats(tmp_path / "runs" / row.run_id(k), "val_unseen", _stats(v))
    res = ct.table6("smoke", tmp_path, rows=["cma", "no-language:cma"])
    language = next(c for c in res.claims if c.id == "S.language.rxr:cma")
    assert "seed check (SR, best.pt, seeds 0,1 pooled" in language.detail and language.verdict() == "held"
    assert list(res.seeds["seeds"]) == ["0", "1", "0,1"] and set(res.seeds["checkpoint"]) == {"best"}  # no last.pt evaluations
    assert not {c[1] for c in _FakeRunner.calls} & {lang.run_id(1), blind.run_id(1)}  # other seeds are read, never trained


def test_table6_pipeline_reports_rows_a_profile_cannot_feed(monkeypatch):
    from dataclasses import replace

    prof = load_profile("smoke")
    empty = replace(prof, episodes=replace(prof.episodes, rxr_train=0))
    _FakeRunner.stats = {("oracle:predictor", "test"): _stats(np.ones(4))}
    _FakeRunner.calls = []
    monkeypatch.setattr(ct, "AgentRunner", _FakeRunner)
    monkeypatch.setattr(ct, "load_profile", lambda name: empty)
    res = ct.table6("smoke", "unused")
    assert not {c[1] for c in _FakeRunner.calls} & {r.run_id(0) for r in ct.TABLE6_ROWS}  # blocked rows are not attempted
    assert all(any(n.startswith(f"row {r.row}:") for n in res.not_run) for r in ct.TABLE6_ROWS)
    assert any(n.startswith("T6.sota") for n in res.not_run) and not res.files and res.claims == []


def test_write_rxr_inference_from_the_run_folder(tmp_path):
    from types import SimpleNamespace

    preds = {"5": [{"position": [0.0, 0.0, 0.0], "heading": 0.0, "stop": False}, {"position": [1.0, 0.0, 0.5], "heading": 0.0, "stop": True}]}
    result_files.write_predictions(tmp_path, "test", preds)
    tasks = [SimpleNamespace(episode=SimpleNamespace(episode_id=5, instruction_extra={"instruction_id": 42}))]
    worlds = []
    runner = SimpleNamespace(run_dir=lambda row: tmp_path,
                             world=lambda dataset, observations=None, sliding=None: worlds.append((dataset, sliding))
                             or SimpleNamespace(tasks=lambda split: tasks))
    path = ct.write_rxr_inference(runner, ct.TABLE6_ROWS[1], "test")
    assert path == tmp_path / "inference_test_rxr.jsonl" and worlds == [("rxr", None)]
    text = path.read_text()
    assert text == result_files.leaderboard_text(result_files.read_predictions(tmp_path, "test"), "rxr", {"5": 42})
    assert text.endswith("\n") and [json.loads(x) for x in text.splitlines()] == [{"instruction_id": 42, "path": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.5]]}]
    assert not hasattr(ct, "rxr_leaderboard_text")  # the library's writer, not a copy
    # an episode without an instruction id: its episode id; a sliding row reads the sliding world's tasks
    tasks[0] = SimpleNamespace(episode=SimpleNamespace(episode_id=5, instruction_extra={}))
    a2_slide = {r.row: r for r in ct.TABLEA2_ROWS}["CMA:slide"]
    doc = json.loads(ct.write_rxr_inference(runner, a2_slide, "test").read_text())
    assert doc["instruction_id"] == 5 and worlds[-1] == ("rxr", True)
    # the R2R format (Table 5): {episode_id: [{position, heading, stop}]}, read back with plain json
    r2r = ct.write_inference(runner, ct.TABLE5_ROWS[1], "test", "r2r")
    assert r2r == tmp_path / "inference_test_r2r.json"
    doc = json.loads(r2r.read_text())
    assert list(doc) == ["5"] and [e["stop"] for e in doc["5"]] == [False, True] and doc["5"][1]["position"] == [1.0, 0.0, 0.5]
