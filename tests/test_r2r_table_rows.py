"""Tables 1, 2 and A1 regenerate a chosen subset of their rows (the notebooks' `rows` parameter)."""

import numpy as np
import pytest

from vlnrepro.experiments import r2r_tables as rt
from vlnrepro.experiments.agent_tables import pick_rows


def _stats(success):
    """Per-episode stats {id: {...}} of a success array."""
    return {str(i): {"success": float(s), "spl": float(s), "distance_to_goal": 1.0, "path_length": 8.0, "ndtw": 0.5,
                     "oracle_success": float(s), "sdtw": 0.0} for i, s in enumerate(success)}


class _FakeRunner:
    """Stands in for AgentRunner: records which rows were regenerated, returns fixed per-episode stats."""

    regenerated: list[str] = []

    def __init__(self, profile, output_dir, seed=0, progress=True):
        self.timings = {}

    def regenerate(self, rows, splits, time_split="", time_episodes=0, retime=False):
        _FakeRunner.regenerated = [r.row for r in rows]
        rng = np.random.default_rng(0)
        evals = {(r.row, s): _stats(rng.random(50) < (0.6 if r.row in ("1", "2") else 0.2)) for r in rows for s in splits}
        return evals, {}


ENDED: list = []  # (rows handed to endings_table, split), per call


@pytest.fixture(autouse=True)
def _no_endings(monkeypatch):
    """The stand-in runners have no run folders: failures.endings_table (tested in test_failures) is recorded instead."""
    import pandas as pd

    ENDED.clear()
    monkeypatch.setattr(rt, "endings_table", lambda runner, rows, evals, split: ENDED.append(([r.row for r in rows], split))
                        or pd.DataFrame([{"row": rows[0].row, "failures": 2, "decision cap %": 50.0, "no candidate %": 0.0,
                                          "chosen STOP %": 50.0}]))


def test_pick_rows_keeps_table_order_and_names_the_table():
    assert [r.row for r in pick_rows(rt.TABLE1_ROWS, ["3", "1"], "Table 1")] == ["1", "3"]
    assert pick_rows(rt.TABLE1_ROWS, None, "Table 1") == rt.TABLE1_ROWS
    with pytest.raises(ValueError, match="Table 2 rows \\['9'\\]"):
        pick_rows(rt.TABLE2_ROWS, ["9"], "Table 2")


def test_table1_subset_regenerates_only_its_rows_and_lists_the_claims_it_cannot_judge(monkeypatch):
    monkeypatch.setattr(rt, "AgentRunner", _FakeRunner)
    res = rt.table1("smoke", "unused", rows=["1", "2", "3"], time_episodes=-1)
    assert _FakeRunner.regenerated == ["1", "2", "3"]
    assert list(res.table["row"]) == ["1", "2", "3"] and list(res.table["teleport"]) == [1, 0, 1]
    assert [c.id for c in res.claims] == ["T1.close"]
    select = next(m for m in res.not_run if m.startswith("T1.select "))
    assert select.startswith("T1.select (needs rows 4; judged without them: SR #1 > #3: ")  # the half rows 1, 3 judge
    assert "#2 > #4" not in select
    assert any(m.startswith("T1.time") for m in res.not_run)
    assert rt.NOT_TIMED in res.not_run  # time_episodes < 0 says that nothing was timed, not only which rows are missing


def test_tableA1_subset_leaves_out_an_agent_without_rows(monkeypatch):
    monkeypatch.setattr(rt, "AgentRunner", _FakeRunner)
    res = rt.tableA1("smoke", "unused", rows=["CMA:mp3d", "CMA:habitat"])
    assert _FakeRunner.regenerated == ["CMA:mp3d", "CMA:habitat"]
    assert list(res.table["agent"]) == ["CMA", "CMA"] and set(res.table["val"]) == {"seen", "unseen"}
    assert list(res.table["mp3d_episodes"]) == [50, 50]
    assert not res.claims and res.not_run[0].startswith("A1.mp3d (needs rows VLN-BERT:mp3d, VLN-BERT:habitat)")


def test_table2_subset(monkeypatch):
    monkeypatch.setattr(rt, "AgentRunner", _FakeRunner)
    res = rt.table2("smoke", "unused", rows=["5", "1"], time_episodes=-1)
    assert ENDED == [(["1", "5"], "val_unseen")]  # the chosen rows' val-unseen failures, in table order
    assert res.figures("t2")["t2_unseen_fail_cap_pct_1"] == 50.0 and len(res.endings) == 1
    assert _FakeRunner.regenerated == ["1", "5"] and list(res.table["dist_m"]) == [0.25, 0.25]
    assert not res.claims and len(res.not_run) == 3 and res.not_run[-1] == rt.NOT_TIMED
    assert "judged without them: SR #5 > #1: " in res.not_run[0] and "#6 > #2" not in res.not_run[0]
    assert rt.table2("smoke", "unused", rows=["5", "1"], time_episodes=0).not_run[-1] != rt.NOT_TIMED


def test_table2_plot_breaks_its_lines_at_rows_not_in_the_table(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setattr(rt, "AgentRunner", _FakeRunner)
    res = rt.table2("smoke", "unused", rows=["1", "4"], time_episodes=-1)
    fig, axes = plt.subplots(1, 3)
    rt.plot_fixed_distance(axes, res.table)
    ours = {line.get_label(): line for line in axes[0].get_lines()}
    x, y = ours["ours: no selection (fixed:D)"].get_data()
    assert list(x) == [0.25, 1.0, 2.0, 3.0]
    assert np.isnan(y[1]) and np.isnan(y[2]) and not np.isnan(y[0]) and not np.isnan(y[3])  # no line through D = 1, 2
    assert len(ours["ours: view selection (fixed-select:D)"].get_xdata()) == 0
    plt.close(fig)


def test_tableA1_claim_names_the_split_of_each_part():
    rng = np.random.default_rng(1)
    evals = {(f"{a}:{g}", s): _stats(rng.random(60) < (0.7 if g == "mp3d" else 0.2))
             for a in ("CMA", "VLN-BERT") for g in ("mp3d", "habitat") for s in rt.SPLITS}
    claims, missing = rt.tableA1claims_of_rows(evals)
    assert not missing and [c.id for c in claims] == ["A1.mp3d"] and claims[0].verdict() == "held"
    for split in rt.SPLITS:
        for a in ("CMA", "VLN-BERT"):
            assert f"SR #{a}:mp3d > #{a}:habitat ({split})" in claims[0].detail


def test_tables_1_and_2_carry_oracle_and_random_controls_of_their_own_action_spaces():
    assert [r.row for r in rt.TABLE1_CONTROLS] == ["oracle:graph-select", "oracle:graph-teleport", "random:graph-select", "random:graph-teleport"]
    spaces = {r.actions for r in rt.TABLE2_CONTROLS}
    assert spaces == {"fixed:1", "fixed:2", "fixed:3", "fixed-select:0.25", "fixed-select:1", "fixed-select:2", "fixed-select:3"}
    assert all(r.group == "control" and not r.trained for r in rt.TABLE1_CONTROLS + rt.TABLE2_CONTROLS)


class _ControlRunner(_FakeRunner):
    """Trained rows succeed 60%, random controls 5%, the oracle of graph-teleport 80% (below the 95% bar), others 100%."""

    def regenerate(self, rows, splits, time_split="", time_episodes=0, retime=False):
        _FakeRunner.regenerated = [r.row for r in rows]
        rng = np.random.default_rng(0)
        rate = {"random": 0.05, "oracle": 1.0}
        out = {}
        for r in rows:
            p = 0.8 if r.row == "oracle:graph-teleport" else rate.get(r.agent, 0.6)
            out.update({(r.row, s): _stats(rng.random(200) < p) for s in splits})
        return out, {}


def test_table1_controls_judge_s_oracle_and_s_random_and_keep_the_paper_flags(monkeypatch):
    monkeypatch.setattr(rt, "AgentRunner", _ControlRunner)
    res = rt.table1("smoke", "unused", time_episodes=-1)
    assert _FakeRunner.regenerated == [r.row for r in rt.TABLE1_ROWS + rt.TABLE1_CONTROLS]
    controls = res.table[res.table["group"] == "control"]
    assert list(controls["select"]) == [1, 0, 1, 0] and list(controls["teleport"]) == [0, 1, 0, 1]
    verdicts = {c.id: c.verdict() for c in res.claims}
    assert verdicts["S.random.t1:2"] == verdicts["S.random.t1:3"] == "held"
    assert verdicts["S.oracle.graph-select"] == "held" and verdicts["S.oracle.graph-teleport"] == "not held"
    assert not any(i.startswith("S.random.t1:1") or i.startswith("S.random.t1:4") for i in verdicts)  # Table 4's
    assert list(rt.vs_paper(res.table, res.table[res.table["group"] == "paper"], ["row"], ["unseen_SR"])["row"]) == ["1", "2", "3", "4"]


def test_table2_controls_without_their_trained_rows_judge_only_the_oracles(monkeypatch):
    monkeypatch.setattr(rt, "AgentRunner", _ControlRunner)
    ids = [r.row for r in rt.TABLE2_CONTROLS]
    res = rt.table2("smoke", "unused", rows=ids, time_episodes=-1)
    assert sorted(c.id for c in res.claims) == sorted(f"S.oracle.{r.actions}" for r in rt.TABLE2_CONTROLS if r.agent == "oracle")
    assert list(res.table["dist_m"]) == [1.0, 2.0, 3.0, 0.25, 1.0, 2.0, 3.0] * 2
    assert res.table["time_s_per_episode"].isna().all() and (res.table["time_episodes"] == 0).all()  # columns kept, untimed
    metrics = ["unseen_SR", "time_s_per_episode"]
    assert rt.vs_paper(res.table, res.table.iloc[:0][["row", "select"] + metrics], ["row", "select"], metrics).empty
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3)
    rt.plot_fixed_distance(axes, res.table)  # controls are not plotted: no paper row, empty lines
    assert all(len(line.get_xdata()) == 0 for ax in axes for line in ax.get_lines())
    plt.close(fig)
    from vlnrepro.experiments import paper_table

    fig, axes = plt.subplots(1, 3)
    rt.plot_fixed_distance(axes, res.table, paper_table("table2"))  # the paper's 4 + 4 rows as dashed lines
    paper_lines = [line for line in axes[0].get_lines() if line.get_label().startswith("paper")]
    assert [len(line.get_xdata()) for line in paper_lines] == [4, 4]
    assert list(paper_lines[1].get_ydata()) == [32.02, 34.81, 33.05, 31.0]  # fixed-select:0.25 / 1 / 2 / 3, unseen SR
    plt.close(fig)


def test_regenerate_times_paper_rows_only(tmp_path):
    from vlnrepro.config import load_profile
    from vlnrepro.experiments.agent_tables import AgentRunner

    runner = AgentRunner(load_profile("smoke"), tmp_path, 0, False)
    timed = []
    runner.train = lambda r: None
    runner.evaluate = lambda r, split: {}
    runner.time_rows = lambda rows, split, n, retime=False: timed.append(([r.row for r in rows], retime)) or {r.row: {"0": 1.0} for r in rows}
    _, times = runner.regenerate(rt.TABLE1_ROWS[:2] + rt.TABLE1_CONTROLS, rt.SPLITS, "val_unseen", 3)
    assert timed == [(["1", "2"], False)] and set(times) == {"1", "2"}  # the paper rows, in one pass
    runner.regenerate(rt.TABLE1_ROWS[:2], rt.SPLITS, "val_unseen", 3, retime=True)
    assert timed[-1] == (["1", "2"], True)


def test_time_claims_are_judged_on_paired_per_episode_seconds():
    rng = np.random.default_rng(1)
    base = rng.uniform(1.0, 2.0, 20)
    times = {r: {str(i): float(v) for i, v in enumerate(base * f)} for r, f in (("1", 1.0), ("2", 5.0), ("3", 1.2), ("4", 3.0))}
    evals = {r: _stats(rng.random(20) < 0.5) for r in ("1", "2", "3", "4")}
    claims, missing = rt.table1claims_of_rows(evals, times)
    assert {c.id: c.verdict() for c in claims}["T1.time"] == "held" and not missing
    slow = {r: {str(i): float(v) for i, v in enumerate(base * (9 - int(r)))} for r in map(str, range(1, 9))}  # faster as D grows
    claims, _ = rt.table2claims_of_rows({r: _stats(np.ones(20)) for r in slow}, slow)
    assert {c.id: c.verdict() for c in claims}["T2.time"] == "held"
    slow["4"] = {k: v * 10 for k, v in slow["4"].items()}  # fixed:3 slower than fixed:2
    claims, _ = rt.table2claims_of_rows({r: _stats(np.ones(20)) for r in slow}, slow)
    assert {c.id: c.verdict() for c in claims}["T2.time"] == "not held"


class _SeedRunner(_FakeRunner):
    """Times its paper rows (row 1 fastest, row 4 slowest) and records which seed timed what."""

    timed: dict[int, list[str]] = {}

    def __init__(self, profile, output_dir, seed=0, progress=True):
        super().__init__(profile, output_dir, seed, progress)
        self.seed, self.untimed = seed, {}

    def run_dir(self, row):
        from pathlib import Path

        return Path("runs") / row.run_id(self.seed)

    def time_rows(self, rows, split="val_unseen", n=10, retime=False):
        _SeedRunner.timed[self.seed] = [r.row for r in rows]
        return {r.row: {str(i): float(r.row) + 0.01 * i for i in range(n)} for r in rows}

    def regenerate(self, rows, splits, time_split="", time_episodes=0, retime=False):
        evals, _ = super().regenerate(rows, splits, time_split, time_episodes, retime)
        paper = [r for r in rows if r.group == "paper"]
        return evals, (self.time_rows(paper, time_split, time_episodes) if time_split and time_episodes > 0 else {})


def test_table1_time_seed_times_the_other_seeds_runs_and_says_so(monkeypatch):
    monkeypatch.setattr(rt, "AgentRunner", _SeedRunner)
    _SeedRunner.timed = {}
    res = rt.table1("smoke", "unused", rows=["1", "2", "3", "4"], time_episodes=3, time_seed=1)
    assert _SeedRunner.timed == {1: ["1", "2", "3", "4"]}  # the table's own seed times nothing
    assert list(res.table["time_run"]) == [f"r2r-cma-{a}-s1" for a in ("graph", "graph-select", "graph-teleport", "lowlevel")]
    assert list(res.table["time_episodes"]) == [3, 3, 3, 3]
    t1 = next(c for c in res.claims if c.id == "T1.time")
    assert t1.verdict() == "held" and "timed on other runs of the same specs: #1 r2r-cma-graph-s1" in t1.detail
    assert "timed on other runs" not in next(c for c in res.claims if c.id == "T1.select").detail
    _SeedRunner.timed = {}
    own = rt.table1("smoke", "unused", rows=["1", "2", "3", "4"], time_episodes=3)
    assert _SeedRunner.timed == {0: ["1", "2", "3", "4"]} and own.table["time_run"].iloc[0] == "r2r-cma-graph-s0"
    assert "timed on other runs" not in next(c for c in own.claims if c.id == "T1.time").detail
