"""Metrics against hand-computed cases (docs/design.md §8)."""

import math

import numpy as np
import pandas as pd
import pytest

from vlnrepro import metrics as M


def line(n, step=1.0, z=0.0):
    return np.stack([np.arange(n) * step, np.zeros(n), np.full(n, z)], axis=1)


def naive_dtw(c):
    n, m = c.shape
    a = np.full((n + 1, m + 1), np.inf)
    a[0, 0] = 0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            a[i, j] = c[i - 1, j - 1] + min(a[i - 1, j], a[i, j - 1], a[i - 1, j - 1])
    return a[n, m]


def test_path_length_hand_computed():
    assert M.path_length([[0, 0, 0], [3, 0, 4], [3, 0, 4], [3, 1, 4]]) == pytest.approx(6.0)
    assert M.path_length([[1, 2, 3]]) == 0.0
    assert M.path_length(np.zeros((0, 3))) == 0.0


def test_dtw_identical_paths_is_zero_and_ndtw_one():
    p = line(5)
    assert M.dtw(p, p) == 0.0
    assert M.ndtw(p, p) == 1.0


def test_dtw_parallel_offset_hand_computed():
    # every point matched to its twin 1 m away: DTW = 5 * 1; nDTW = exp(-5 / (5 * 3))
    q, r = line(5), line(5, z=1.0)
    assert M.dtw(q, r) == pytest.approx(5.0)
    assert M.ndtw(q, r) == pytest.approx(math.exp(-1 / 3))


def test_dtw_different_lengths_hand_computed():
    # query [0, 2] vs reference [0, 1, 2] on a line: costs [[0,1,2],[2,1,0]] -> best warp 0 + 1 + 0 = 1
    q = np.array([[0, 0, 0], [2, 0, 0]], float)
    r = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    assert M.dtw(q, r) == pytest.approx(1.0)
    assert M.ndtw(q, r) == pytest.approx(math.exp(-1 / 9))
    # single query point at the start against 3 points: 0 + 1 + 2
    assert M.dtw(q[:1], r) == pytest.approx(3.0)


def test_dtw_disjoint_paths_small_ndtw():
    q, r = line(4), line(4, z=100.0)
    assert M.dtw(q, r) == pytest.approx(400.0)
    assert M.ndtw(q, r) == pytest.approx(math.exp(-400 / 12))
    assert M.ndtw(q, r) < 1e-10


def test_dtw_matches_naive_on_random_costs_both_orientations():
    rng = np.random.default_rng(0)
    for n, m in [(1, 1), (1, 6), (6, 1), (7, 13), (20, 9)]:
        c = rng.random((n, m)) * 4
        assert M.dtw_from_costs(c) == pytest.approx(naive_dtw(c))
        assert M.dtw_from_costs(c.T) == pytest.approx(naive_dtw(c))


def test_dtw_with_unreachable_inf_costs():
    c = np.array([[0.0, np.inf], [np.inf, 0.0]])
    assert M.dtw_from_costs(c) == 0.0  # the diagonal avoids the inf cells
    assert M.dtw_from_costs(np.full((2, 2), np.inf)) == math.inf
    assert M.ndtw(line(2), line(2), dist=lambda p, q: math.inf) == 0.0


def test_custom_distance_is_used():
    calls = []

    def manhattan(p, q):
        calls.append(1)
        return float(np.abs(p - q).sum())

    q = np.array([[0, 0, 0]], float)
    r = np.array([[1, 0, 1]], float)
    assert M.dtw(q, r, dist=manhattan) == 2.0
    assert calls


def test_spl_hand_computed():
    assert M.spl(True, 10.0, 12.5) == pytest.approx(0.8)
    assert M.spl(True, 10.0, 8.0) == pytest.approx(1.0)  # shorter than d0 is capped
    assert M.spl(False, 10.0, 10.0) == 0.0
    assert M.spl(True, 0.0, 0.0) == 1.0
    assert M.spl(True, math.inf, 5.0) == 0.0


def test_sdtw_is_success_times_ndtw():
    q, r = line(5), line(5, z=1.0)
    assert M.sdtw(q, r, True) == pytest.approx(M.ndtw(q, r))
    assert M.sdtw(q, r, False) == 0.0


def test_success_threshold_conventions():
    assert M.is_within(3.0) is True
    assert M.is_within(3.0, strict=True) is False
    assert M.is_within(2.99, strict=True) is True


def test_episode_metrics_detour_hand_computed():
    ref = line(5)  # 0..4 m
    detour = np.array([[0, 0, 0], [0, 0, 3], [4, 0, 3], [4, 0, 0]], float)  # TL = 3 + 4 + 3 = 10
    m = M.episode_metrics(detour, ref, goal=ref[-1], shortest_distance=4.0, called_stop=True)
    assert m["TL"] == pytest.approx(10.0)
    assert m["NE"] == 0.0 and m["SR"] == 1.0 and m["OSR"] == 1.0
    assert m["SPL"] == pytest.approx(0.4)
    assert 0 < m["nDTW"] < 1 and m["SDTW"] == pytest.approx(m["nDTW"])


def test_episode_metrics_no_stop_and_oracle_success():
    ref = line(9)  # goal at x=8
    path = np.array([[0, 0, 0], [8, 0, 0], [8, 0, 10]], float)  # passes the goal, ends 10 m away
    m = M.episode_metrics(path, ref, ref[-1], 8.0, called_stop=True)
    assert m["OSR"] == 1.0 and m["SR"] == 0.0 and m["NE"] == pytest.approx(10.0)
    m2 = M.episode_metrics(ref, ref, ref[-1], 8.0, called_stop=False)
    assert m2["SR"] == 0.0 and m2["SDTW"] == 0.0 and m2["nDTW"] == 1.0


def test_unreachable_goal_is_inf_and_failure():
    ref = line(3)
    m = M.episode_metrics(ref, ref, ref[-1], 2.0, dist=lambda p, q: math.inf)
    assert m["NE"] == math.inf and m["SR"] == 0.0 and m["OSR"] == 0.0


def test_aggregate_percent_and_unreachable_count():
    df = M.episode_table([
        {"TL": 10, "NE": 1.0, "OSR": 1, "SR": 1, "SPL": 0.5, "nDTW": 0.8, "SDTW": 0.8},
        {"TL": 20, "NE": math.inf, "OSR": 0, "SR": 0, "SPL": 0.0, "nDTW": 0.2, "SDTW": 0.0},
    ])
    agg = M.aggregate(df)
    assert agg["SR"] == 50.0 and agg["SPL"] == 25.0 and agg["nDTW"] == pytest.approx(50.0)
    assert agg["TL"] == 15.0 and agg["NE"] == 1.0 and agg["n_unreachable"] == 1


def test_count_difference_and_pct_open():
    d = M.count_difference([3, 1, 5], [2, 3, 5])
    assert d["abs_delta"] == pytest.approx(1.0) and d["signed_delta"] == pytest.approx(-1 / 3)
    assert M.pct_open([[True, False], [True, True]]) == 75.0
    assert math.isnan(M.pct_open([[], []]))


def test_chamfer_and_hausdorff_hand_computed():
    a = np.array([[0, 0], [1, 0]], float)
    b = np.array([[0, 1]], float)
    # a->b: 1, sqrt(2) ; b->a: 1
    assert M.chamfer(a, b) == pytest.approx(0.5 * ((1 + math.sqrt(2)) / 2 + 1))
    assert M.hausdorff(a, b) == pytest.approx(math.sqrt(2))
    assert M.chamfer(a, a) == 0.0 and M.hausdorff(a, a) == 0.0


def test_point_set_metrics_empty_sets_explicit():
    a = np.array([[0, 0]], float)
    assert M.chamfer([], []) == 0.0 and M.hausdorff([], []) == 0.0
    assert M.chamfer(a, []) == math.inf and M.hausdorff([], a) == math.inf
