"""The agent tables' figures: ours with 95% error bars beside the paper's values, readable labels, rows not run marked."""

import itertools

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from vlnrepro.experiments import figures  # noqa: E402
from vlnrepro.experiments.paper import paper_table  # noqa: E402

RESAMPLES = 300


def _episodes(n: int, p: float, seed: int) -> dict[str, dict[str, float]]:
    """n episodes of a row with success rate about p (SPL a bit lower), NE and nDTW."""
    rng = np.random.default_rng(seed)
    ok = rng.random(n) < p
    return {str(900 + i): {"success": float(s), "spl": float(s) * 0.8, "ndtw": 0.5, "distance_to_goal": 3.0, "path_length": 9.0}
            for i, s in enumerate(ok)}


def _evals(rows, split="val_unseen", n=60):
    return {(r, split): _episodes(n, 0.2 + 0.05 * i, i) for i, r in enumerate(rows)}


def _overlaps(boxes) -> list[tuple[int, int]]:
    """Pairs of bounding boxes (display units) that overlap."""
    return [(i, j) for (i, a), (j, b) in itertools.combinations(enumerate(boxes), 2)
            if a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1]


def _bars(ax, label):
    return next(c for c in ax.containers if c.get_label() == label)


def test_row_intervals_are_the_mean_with_a_bootstrap_interval_around_it():
    evals = {("1", "val_unseen"): _episodes(80, 0.4, 0), ("2", "val_unseen"): {str(i): {"success": 1.0, "spl": 0.5} for i in range(20)}}
    t = figures.row_intervals(evals, ["1", "2", "3"], "val_unseen", ["SR", "SPL"], n_resamples=RESAMPLES).set_index("row")
    sr = np.mean([s["success"] for s in evals[("1", "val_unseen")].values()]) * 100
    assert t.loc["1", "SR"] == pytest.approx(sr) and t.loc["1", "SR_lo"] < sr < t.loc["1", "SR_hi"]
    assert (t.loc["2", ["SR", "SR_lo", "SR_hi"]] == 100.0).all() and t.loc["2", "SPL"] == pytest.approx(50.0)
    assert t.loc["3", "episodes"] == 0 and np.isnan(t.loc["3", "SR"])  # a row without episodes: NaN, not 0


def test_table_figure_has_the_paper_values_error_bars_and_marks_rows_not_run():
    paper = paper_table("table4")
    evals = _evals([str(r) for r in range(1, 10)])  # row 10 never trained
    fig = figures.table_figure("table4", evals, paper, n_resamples=RESAMPLES)
    ours = figures.ours_values(figures.FIGURES["table4"], evals, n_resamples=RESAMPLES)
    axes = fig.axes
    assert [ax.get_title() for ax in axes] == ["SR", "SPL"]
    for ax, m in zip(axes, ("SR", "SPL")):
        theirs = [b.get_width() for b in _bars(ax, "paper")]
        assert theirs == pytest.approx(paper[f"unseen_{m}"].tolist())  # the paper's ten rows, in order
        mine = _bars(ax, "ours (95% interval)")
        assert [b.get_width() for b in mine][:9] == pytest.approx(ours[m][:9].tolist())
        segments = mine.errorbar.lines[2][0].get_segments()
        ends = np.array([(s[0][0], s[1][0]) for s in segments])
        assert ends[:9] == pytest.approx(ours[[f"{m}_lo", f"{m}_hi"]].to_numpy()[:9])  # the 95% interval of each row
        texts = [t.get_text() for t in ax.texts]
        assert texts[-1] == "not run" and texts[:9] == [f"{v:.1f}" for v in ours[m][:9]]  # row 10; our values written
    labels = [t.get_text() for t in axes[0].get_yticklabels()]
    assert labels[0] == "#1 CMA graph" and labels[1] == "#2 CMA graph -> predictor" and labels[-1] == "#10 VLN-BERT lowlevel"
    plt.close(fig)


@pytest.mark.parametrize("name", sorted(figures.FIGURES))
def test_labels_title_and_legend_do_not_overlap(name):
    spec = figures.FIGURES[name]
    paper = paper_table(name)
    fig = figures.table_figure(name, _evals([line.row for line in spec.lines], spec.split), paper, n_resamples=RESAMPLES)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax0 = fig.axes[0]
    ticks = [t.get_window_extent(renderer) for t in ax0.get_yticklabels() if t.get_text()]
    assert len(ticks) == len(spec.lines) and not _overlaps(ticks)
    for ax in fig.axes:
        xt = [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_text()]
        assert not _overlaps(xt)
    panels = [ax.get_window_extent(renderer) for ax in fig.axes]
    assert not _overlaps(panels)
    for ax, box in zip(fig.axes, panels):  # the values written beside the bars stay inside their panel
        assert all(box.x0 <= t.get_window_extent(renderer).x0 and t.get_window_extent(renderer).x1 <= box.x1 for t in ax.texts)
    head = [fig.legends[0].get_window_extent(renderer), fig._suptitle.get_window_extent(renderer)]
    assert not _overlaps(head + panels) and not _overlaps(head + ticks)
    assert all(np.isfinite(_bars(ax, "paper")[0].get_width()) for ax in fig.axes)  # every figure has the paper's numbers
    plt.close(fig)


def test_comparison_figure_without_a_paper_number_draws_ours_only():
    ours = pd.DataFrame({"label": ["a", "b"], "SR": [40.0, 50.0], "SR_lo": [35.0, 44.0], "SR_hi": [45.0, 55.0]})
    paper = pd.DataFrame({"label": ["a", "b"], "SR": [42.0, np.nan]})
    fig = figures.comparison_figure(ours, paper, ["SR"], "t")
    ax = fig.axes[0]
    assert [b.get_width() for b in _bars(ax, "ours (95% interval)")] == [40.0, 50.0]
    assert _bars(ax, "paper")[0].get_width() == 42.0 and np.isnan(_bars(ax, "paper")[1].get_width())
    assert [t.get_text() for t in ax.texts] == ["40.0", "50.0"]  # both rows have our number
    plt.close(fig)


def test_distance_figure_draws_both_groups_with_intervals_and_the_paper_dashed():
    rows = [str(r) for r in range(1, 9)]
    evals = _evals(rows)
    evals.pop(("3", "val_unseen"))  # a row not run breaks its line
    times = {r: {str(900 + i): 1.0 + i + int(r) for i in range(10)} for r in rows}
    fig = figures.distance_figure(evals, times, paper_table("table2"), n_resamples=RESAMPLES)
    sr, spl, time_ax = fig.axes
    assert len(sr.containers) == 2 and all(c.has_yerr for c in sr.containers)
    dashed = [line for line in sr.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 2 and sorted(dashed[0].get_ydata()) == sorted(paper_table("table2").query("select == 0")["unseen_SR"])
    no_select = sr.containers[0].lines[0].get_ydata()
    assert np.isnan(no_select).sum() == 1  # row 3 (D = 2 m, no selection)
    assert np.nanmax(time_ax.containers[0].lines[0].get_ydata()) == pytest.approx(1 + 4.5 + 4)  # row 4, the slowest of no selection
    plt.close(fig)
