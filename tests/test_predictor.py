"""Tests of the waypoint predictor: geometry, targets, NMS, models, training/resume, API and evaluation."""

from __future__ import annotations

import math
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest
import torch
from torch import nn

from vlnrepro.io_utils import DataError
from vlnrepro.predictor import (
    Candidate,
    NMSConfig,
    PredictorData,
    PredictorModelConfig,
    PredictorTrainConfig,
    TargetConfig,
    WaypointPredictor,
    build_model,
    build_predictor_data,
    cell_to_polar,
    evaluate_heatmaps,
    gaussian_heatmap,
    load_predictor,
    nms,
    node_metrics,
    node_targets,
    obstacle_map,
    polar_to_cell,
    polar_to_world,
    rotate_views,
    select_threshold,
    sector_bins,
    train_predictor,
    view_of_bin,
    world_to_polar,
)
from vlnrepro.predictor.data import pad_neighbours
from vlnrepro.predictor.models import neighbour_mask
from vlnrepro.predictor.nms import nms_released

DEG = math.pi / 180
TINY = PredictorModelConfig(
    rgb_dim=8, depth_dim=6, proj_dim=12, hidden=12, n_layers=2, n_heads=3, ff_dim=24, mlp_hidden=16,
    unet_in=4, unet_channels=(4, 8, 8),
)




def open_rays(position: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """No obstacles: every ray free to 3 m."""
    return np.full(len(headings), 3.0)


def star_graph(centre: np.ndarray, heading: float, polars: list[tuple[float, float]]) -> nx.Graph:
    """Node 'c' at centre with neighbours at the given (angle, distance) relative to heading."""
    g = nx.Graph()
    g.add_node("c", position=np.asarray(centre, float))
    for i, (a, d) in enumerate(polars):
        g.add_node(f"n{i}", position=polar_to_world(centre, heading, a, d))
        g.add_edge("c", f"n{i}", weight=d)
    return g


def circ_diff(a: float, b: float) -> float:
    """Absolute circular difference of two angles (radians)."""
    d = (a - b) % (2 * math.pi)
    return min(d, 2 * math.pi - d)


# ------------------------------------------------------------------ geometry and targets


def test_convention_right_is_plus_x() -> None:
    """Heading 0 faces -z; a point at +x is 90 deg clockwise (to the right) -> angle bin 30."""
    polar = world_to_polar(np.zeros(3), 0.0, np.array([[2.0, 0.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(polar[:, 0], [math.pi / 2, 0.0, 3 * math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(polar[:, 1], [2.0, 1.0, 1.0])
    assert polar_to_cell(math.pi / 2, 2.0) == (30, 7)
    np.testing.assert_allclose(polar_to_world(np.zeros(3), 0.0, math.pi / 2, 1.0), [1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("angle_deg", [0.0, 1.4, 44.0, 90.0, 181.3, 270.0, 355.0, 358.4, 359.9])
@pytest.mark.parametrize("dist", [0.25, 1.1, 2.0, 3.0])
def test_waypoint_lands_in_its_cell_and_decodes_back(angle_deg: float, dist: float) -> None:
    """A neighbour at a known bearing/distance peaks in the right cell; the cell decodes back within one bin."""
    centre, heading = np.array([1.0, 0.3, -2.0]), 0.7
    g = star_graph(centre, heading, [(angle_deg * DEG, dist)])
    t = node_targets(g, "c", heading, open_rays)
    k, j = np.unravel_index(np.argmax(t["heatmap"]), t["heatmap"].shape)
    assert (k, j) == polar_to_cell(angle_deg * DEG, dist)
    assert k == round(angle_deg / 3) % 120
    a, d = cell_to_polar(k, j)
    assert circ_diff(a, angle_deg * DEG) <= 1.5 * DEG + 1e-9
    assert abs(d - dist) <= 0.125 + 1e-9
    np.testing.assert_allclose(t["neighbours"], [[angle_deg * DEG % (2 * math.pi), dist]], atol=1e-9)


def test_heatmap_peak_and_code_sigma_with_wrap() -> None:
    """Peak 10; code sigma = 1 angle bin x 2 distance bins; angle wraps across 0."""
    hm = gaussian_heatmap(np.array([[119, 5]]), TargetConfig(smoothing="code"))
    assert hm.dtype == np.float32 and hm.shape == (120, 12)
    assert hm.max() == pytest.approx(10.0)
    assert hm[0, 5] == pytest.approx(10 * math.exp(-0.5))  # one angle bin away, across 360 deg
    assert hm[0, 5] == pytest.approx(hm[118, 5])
    assert hm[119, 7] == pytest.approx(10 * math.exp(-0.5))  # two distance bins away
    paper = gaussian_heatmap(np.array([[0, 5]]), TargetConfig(smoothing="paper"))
    assert paper[5, 5] == pytest.approx(10 * math.exp(-0.5))  # 15 deg = 5 bins
    assert paper[0, 12 - 1] == pytest.approx(10 * math.exp(-0.5 * (6 / 7) ** 2))


def test_two_neighbours_combine_by_max() -> None:
    """Overlapping Gaussians combine by max, so each peak stays 10."""
    hm = gaussian_heatmap(np.array([[10, 3], [11, 3]]))
    assert hm[10, 3] == pytest.approx(10.0) and hm[11, 3] == pytest.approx(10.0)
    assert hm.max() == pytest.approx(10.0)


def test_obstacle_first_masking() -> None:
    """Cells beyond the first obstacle along a ray are obstacle cells and zeroed in the target."""
    centre, heading = np.zeros(3), 0.0
    g = star_graph(centre, heading, [(30 * DEG, 2.0)])  # angle bin 10, distance bin 7

    def rays(position: np.ndarray, headings: np.ndarray) -> np.ndarray:
        free = np.full(120, 3.0)
        free[10] = 1.0  # ray 10 blocked after 1 m
        free[11] = 2.0
        return free

    t = node_targets(g, "c", heading, rays)
    obs = t["obstacle"]
    assert obs.dtype == bool
    assert not obs[10, :4].any() and obs[10, 4:].all()  # centres 0.25..1.0 free, 1.25.. blocked
    assert not obs[11, :8].any() and obs[11, 8:].all()
    assert (t["heatmap"][10, 4:] == 0).all() and t["heatmap"][10, 3] > 0
    assert t["heatmap"][11, 7] == pytest.approx(10 * math.exp(-0.5))  # neighbouring ray still open at 2 m
    unmasked = node_targets(g, "c", heading, rays, TargetConfig(obstacle_first=False))
    assert unmasked["heatmap"][10, 7] == pytest.approx(10.0)
    np.testing.assert_array_equal(obstacle_map(np.full(120, 3.0)), np.zeros((120, 12), bool))


def test_node_without_neighbour_in_range_is_skipped() -> None:
    """Neighbours closer than 0.25 m or farther than 3.25 m do not count; such a node has no target."""
    g = star_graph(np.zeros(3), 0.0, [(0.0, 0.1), (1.0, 4.0)])
    assert node_targets(g, "c", 0.0, open_rays) is None
    g2 = star_graph(np.zeros(3), 0.0, [(0.0, 0.1), (1.0, 3.25)])
    t = node_targets(g2, "c", 0.0, open_rays)
    assert t is not None and len(t["neighbours"]) == 1 and t["neighbour_ids"] == ["n1"]


def test_views_and_sectors() -> None:
    """View i's sector is bins 10i-5 .. 10i+4; view_of_bin inverts it."""
    np.testing.assert_array_equal(sector_bins(0), [115, 116, 117, 118, 119, 0, 1, 2, 3, 4])
    np.testing.assert_array_equal(sector_bins(6), np.arange(55, 65))
    for v in range(12):
        assert all(view_of_bin(k) == v for k in sector_bins(v))


def test_rotation_augmentation_matches_turned_heading() -> None:
    """Turning the heading right by 30 deg == rolling views by -1 and heatmap bins by -10."""
    centre, heading = np.zeros(3), 0.4
    g = star_graph(centre, heading, [(20 * DEG, 1.0), (200 * DEG, 2.5)])
    t0 = node_targets(g, "c", heading, open_rays)
    t1 = node_targets(g, "c", heading - 30 * DEG, open_rays)

    def feats(h: float) -> np.ndarray:
        world = h - np.arange(12) * 30 * DEG  # view i faces world heading h - 30 deg * i
        return np.stack([np.cos(world), np.sin(world)], axis=1)

    r_rgb, r_depth, r_hm = rotate_views(feats(heading), feats(heading), t0["heatmap"], 1)
    np.testing.assert_allclose(r_rgb, feats(heading - 30 * DEG), atol=1e-12)
    np.testing.assert_allclose(r_hm, t1["heatmap"], atol=1e-5)


# ------------------------------------------------------------------ NMS


def spike_map(cells: list[tuple[int, int, float]]) -> np.ndarray:
    """Zero heatmap with the given (k, j, value) cells."""
    hm = np.zeros((120, 12), np.float32)
    for k, j, v in cells:
        hm[k, j] = v
    return hm


def test_nms_wraps_at_360() -> None:
    """Peaks at 358 deg and 2 deg (bins 119 and 1) are inside one +-15 deg window: one peak survives."""
    for first, second in [((119, 4, 9.0), (1, 6, 8.0)), ((1, 6, 9.0), (119, 4, 8.0))]:
        peaks = nms(spike_map([first, second]), NMSConfig(threshold=1.0))
        assert [(p.angle_bin, p.dist_bin) for p in peaks] == [first[:2]]
    # the released NMS pads only one wrapped row: a peak at bin 1 does not suppress bin 119 ...
    rel = nms_released(spike_map([(1, 6, 9.0), (119, 4, 8.0)]), NMSConfig(variant="released"))
    assert {(p.angle_bin, p.dist_bin) for p in rel} >= {(119, 4), (1, 6)}
    assert len(rel) <= 5


def test_nms_window_inclusive_and_at_most_five() -> None:
    """+-5 bins inclusive suppressed; at most 5 peaks; no two within the window; threshold applies."""
    hm = spike_map([(10, 0, 9.0), (15, 3, 8.0), (16, 3, 7.9)] + [(30 + 12 * i, 2, 6.0 - 0.1 * i) for i in range(6)])
    peaks = nms(hm, NMSConfig(threshold=0.5))
    assert len(peaks) == 5
    ks = [p.angle_bin for p in peaks]
    assert 15 not in ks and 16 in ks  # 15 is 5 bins from 10 (suppressed), 16 is 6 bins away
    for a in ks:
        for b in ks:
            if a != b:
                assert min((a - b) % 120, (b - a) % 120) > 5
    assert [p.score for p in peaks] == sorted([p.score for p in peaks], reverse=True)
    assert [p.angle_bin for p in nms(hm, NMSConfig(threshold=7.95))] == [10]
    assert [p.angle_bin for p in nms(hm, NMSConfig(threshold=7.85))] == [10, 16]
    rng = np.random.default_rng(0)
    for _ in range(20):
        r = nms(rng.normal(size=(120, 12)), NMSConfig(threshold=-np.inf))
        assert len(r) == 5


# ------------------------------------------------------------------ models


@pytest.mark.parametrize("kind", ["transformer", "baseline", "unet"])
def test_model_output_shapes(kind: str) -> None:
    """Every model maps (B,12,D) features to (B,120,12)."""
    torch.manual_seed(0)
    m = build_model(kind, TINY)
    out = m(torch.randn(3, 12, 8), torch.randn(3, 12, 6))
    assert out.shape == (3, 120, 12)


def _sector_change(kind: str, cfg: PredictorModelConfig, view: int) -> np.ndarray:
    """Max |change| of each view's sector output when only view `view`'s features change."""
    torch.manual_seed(0)
    m = build_model(kind, cfg).eval()
    rgb, depth = torch.randn(1, 12, 8), torch.randn(1, 12, 6)
    rgb2 = rgb.clone()
    rgb2[0, view] += 3.0
    with torch.no_grad():
        d = (m(rgb2, depth) - m(rgb, depth)).abs()[0].numpy()
    return np.array([d[sector_bins(v)].max() for v in range(12)])


def test_circular_attention_mask() -> None:
    """1 layer: view 0 reaches only views 11, 0, 1; 2 layers: 10..2; view 6 never."""
    one = _sector_change("transformer", replace(TINY, n_layers=1, dropout=0.0), 0)
    assert (one[[11, 0, 1]] > 1e-6).all()
    assert (one[2:11] == 0).all()
    two = _sector_change("transformer", replace(TINY, dropout=0.0), 0)
    assert (two[[10, 11, 0, 1, 2]] > 1e-6).all() and (two[3:10] == 0).all()
    mask = neighbour_mask(1)
    assert mask[0, 11] == 0 and mask[0, 1] == 0 and mask[0, 2] == -math.inf


def test_baseline_maps_each_view_to_its_own_sector() -> None:
    """Changing view 3 changes only bins 25..34 of the baseline's heatmap."""
    ch = _sector_change("baseline", TINY, 3)
    assert ch[3] > 1e-6 and (np.delete(ch, 3) == 0).all()


def test_unet_pads_circularly_on_angle() -> None:
    """A change in view 11 (bins 105..114) reaches bins 0..9 only through the 360-degree wrap; view 5 stays put."""
    ch = _sector_change("unet", TINY, 11)
    assert ch[0] > 1e-7 and ch[1] > 1e-7  # bins 115..4 and 5..14
    assert ch[5] == 0 and ch[6] == 0


@pytest.mark.parametrize("position", ["none", "relative"])
def test_transformer_rotation_equivariance(position: str) -> None:
    """Without absolute embeddings, rolling the views by one rolls the heatmap by 10 bins."""
    torch.manual_seed(0)
    m = build_model("transformer", replace(TINY, dropout=0.0, position=position)).eval()
    rgb, depth = torch.randn(2, 12, 8), torch.randn(2, 12, 6)
    with torch.no_grad():
        a = m(rgb, depth)
        b = m(torch.roll(rgb, -1, 1), torch.roll(depth, -1, 1))
    torch.testing.assert_close(b, torch.roll(a, -10, 1), atol=1e-5, rtol=1e-5)


# ------------------------------------------------------------------ data, training, resume


def synthetic_data(n: int, seed: int) -> PredictorData:
    """Learnable toy data: the rgb feature of a view says whether its sector holds a waypoint at 1 m."""
    rng = np.random.default_rng(seed)
    rgb = np.zeros((n, 12, 8), np.float32)
    depth = rng.normal(size=(n, 12, 6)).astype(np.float32)
    hms, nbrs = [], []
    for i in range(n):
        views = rng.choice(12, size=rng.integers(1, 4), replace=False)
        rgb[i, views, 0] = 1.0
        cells = np.array([[(10 * v) % 120, 3] for v in views])
        hms.append(gaussian_heatmap(cells))
        nbrs.append(np.stack([cells[:, 0] * 3 * DEG, np.full(len(cells), 1.0)], axis=1))
    return PredictorData(
        rgb=rgb, depth=depth, heatmap=np.stack(hms), obstacle=np.zeros((n, 120, 12), bool),
        neighbours=pad_neighbours(nbrs), position=rng.normal(size=(n, 3)), heading=rng.uniform(0, 6, n),
        scene=np.array(["s"] * n), node=np.array([str(i) for i in range(n)]),
    )


def test_data_roundtrip_and_errors(tmp_path) -> None:
    """save/load preserves every field; a missing field raises DataError naming it."""
    d = synthetic_data(5, 0)
    p = d.save(tmp_path / "d.npz")
    e = PredictorData.load(p)
    for f in ("rgb", "heatmap", "obstacle", "neighbours", "scene", "node"):
        np.testing.assert_array_equal(getattr(d, f), getattr(e, f))
    assert e.n_targets.tolist() == d.n_targets.tolist()
    arrays = {f: getattr(d, f) for f in ("rgb", "depth", "heatmap")}
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(DataError, match="obstacle"):
        PredictorData.load(tmp_path / "bad.npz")


def test_build_predictor_data_skips_isolated_nodes() -> None:
    """Graph nodes without neighbours in range are skipped; features come from the callable."""
    g = star_graph(np.zeros(3), 0.0, [(0.0, 1.0), (1.0, 2.0)])
    g.add_node("far", position=np.array([10.0, 0.0, 0.0]))
    calls = []

    def feature_fn(scene: str, pos: np.ndarray, heading: float) -> dict:
        calls.append((scene, heading))
        return {"rgb": np.ones((12, 8)), "depth": np.zeros((12, 6))}

    d = build_predictor_data({"s0": g}, feature_fn, {"s0": open_rays}, seed=1, progress=False)
    assert sorted(d.node.tolist()) == ["c", "n0", "n1"]
    assert len(calls) == 3 and d.rgb.shape == (3, 12, 8)
    assert d.n_targets[d.node.tolist().index("c")] == 2


def small_cfg(**kw) -> PredictorTrainConfig:
    """Tiny fast training config."""
    return PredictorTrainConfig(**{"epochs": 4, "batch_size": 16, "lr": 1e-2, "model": TINY, **kw})


def test_training_reduces_loss(tmp_path) -> None:
    """A few epochs on learnable toy data reduce the training and validation loss; best.pt loads."""
    train, val = synthetic_data(64, 0), synthetic_data(16, 1)
    rec = train_predictor("baseline", train, val, small_cfg(epochs=6), tmp_path / "run", seed=0, progress=False)
    h = rec["history"]
    assert h[-1]["train_loss"] < 0.8 * h[0]["train_loss"]
    assert min(r["val_loss"] for r in h) < h[0]["val_loss"]
    assert rec["best_epoch"] == int(np.argmin([r["val_loss"] for r in h]))
    pred = load_predictor(rec["best_checkpoint"])
    cands, hm = pred.predict_waypoints({"rgb": val.rgb[0], "depth": val.depth[0]})
    assert hm.shape == (120, 12) and all(isinstance(c, Candidate) for c in cands)


def test_resume_equals_uninterrupted(tmp_path) -> None:
    """Interrupt after 2 epochs and resume: the same losses and weights as an uninterrupted run."""
    train, val = synthetic_data(40, 0), synthetic_data(8, 1)
    cfg = small_cfg(rotation_augment=True, model=replace(TINY, dropout=0.2))
    full = train_predictor("transformer", train, val, cfg, tmp_path / "a", seed=3, progress=False)
    part = train_predictor("transformer", train, val, cfg, tmp_path / "b", seed=3, stop_after=2, progress=False)
    assert part["epochs_done"] == 2 and not part["completed"]
    resumed = train_predictor("transformer", train, val, cfg, tmp_path / "b", seed=3, progress=False)
    assert resumed["completed"]
    assert [r["train_loss"] for r in resumed["history"]] == [r["train_loss"] for r in full["history"]]
    assert [r["val_loss"] for r in resumed["history"]] == [r["val_loss"] for r in full["history"]]
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(DataError, match="spec_hash"):
        train_predictor("transformer", train, val, replace(cfg, lr=1e-4), tmp_path / "b", seed=3, progress=False)


# ------------------------------------------------------------------ API and evaluation


class FixedModel(nn.Module):
    """A 'model' that outputs given heatmaps regardless of input (row b of the batch -> maps[b])."""

    def __init__(self, maps: np.ndarray):
        super().__init__()
        self.maps = torch.as_tensor(maps)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.maps[: rgb.shape[0]]


def test_predict_waypoints_geometry() -> None:
    """Candidates carry the bin-centre polar, the containing view and the world position."""
    hm = spike_map([(30, 3, 9.0), (118, 7, 6.0)])
    pred = WaypointPredictor(FixedModel(hm[None]), NMSConfig(threshold=1.0))
    feats = {"rgb": np.zeros((12, 8)), "depth": np.zeros((12, 6))}
    cands, out = pred.predict_waypoints(feats, position=np.array([0.0, 0.5, 0.0]), heading=0.0)
    np.testing.assert_array_equal(out, hm)
    assert [(c.angle_bin, c.dist_bin, c.view) for c in cands] == [(30, 3, 3), (118, 7, 0)]
    assert cands[0].angle == pytest.approx(math.pi / 2) and cands[0].distance == pytest.approx(1.0)
    np.testing.assert_allclose(cands[0].position, [1.0, 0.5, 0.0], atol=1e-12)  # 90 deg right of -z is +x
    with pytest.raises(Exception):
        cands[0].score = 0.0  # frozen
    batch, maps = pred.predict_waypoints_batch({"rgb": np.zeros((1, 12, 8)), "depth": np.zeros((1, 12, 6))})
    assert batch[0][0].position is None and maps.shape == (1, 120, 12)


def test_node_metrics_hand_computed() -> None:
    """Targets (0deg,1m), (90deg,1m); prediction (0deg,1.5m)."""
    m = node_metrics(np.array([[0.0, 1.5]]), np.array([[0.0, 1.0], [math.pi / 2, 1.0]]))
    far = math.sqrt(1 + 1.5**2)
    assert m["abs_delta"] == 1 and m["delta"] == -1
    assert m["chamfer"] == pytest.approx(0.5 * (0.5 + (0.5 + far) / 2))
    assert m["hausdorff"] == pytest.approx(far)
    # no mirroring: a prediction at 90 deg right matches a target at 90 deg right exactly
    assert node_metrics(np.array([[math.pi / 2, 1.0]]), np.array([[math.pi / 2, 1.0]]))["chamfer"] == 0.0


def test_evaluate_heatmaps_hand_computed() -> None:
    """|Δ|, signed Δ, pooled %Open, Chamfer/Hausdorff means, empty prediction handling."""
    nbrs = pad_neighbours([np.array([[0.0, 1.0]]), np.array([[math.pi / 2, 2.0]]), np.array([[0.0, 1.0], [math.pi, 1.0]])])
    n = 3
    data = PredictorData(
        rgb=np.zeros((n, 12, 8), np.float32), depth=np.zeros((n, 12, 6), np.float32),
        heatmap=np.zeros((n, 120, 12), np.float32), obstacle=np.zeros((n, 120, 12), bool), neighbours=nbrs,
        position=np.zeros((n, 3)), heading=np.zeros(n), scene=np.array(["a", "a", "b"]), node=np.array(["0", "1", "2"]),
    )
    maps = np.stack([
        spike_map([(0, 3, 9.0), (60, 3, 9.0)]),  # node 0: (0deg,1m) and (180deg,1m); target (0deg,1m)
        spike_map([(30, 7, 9.0)]),  # node 1: (90deg, 2m) exact
        spike_map([]),  # node 2: nothing predicted
    ])

    def unobstructed(a: np.ndarray, b: np.ndarray) -> bool:
        return b[2] < 0.5  # open unless the waypoint lies behind (+z) the node

    df, s = evaluate_heatmaps(maps, data, NMSConfig(threshold=1.0), {"a": unobstructed, "b": unobstructed})
    assert df["n_pred"].tolist() == [2, 1, 0] and df["n_target"].tolist() == [1, 1, 2]
    assert s["abs_delta"] == pytest.approx((1 + 0 + 2) / 3)
    assert s["signed_delta"] == pytest.approx((1 + 0 - 2) / 3)
    assert s["pct_open"] == pytest.approx(100 * 2 / 3)  # pooled: 1 of 2 open at node 0, 1 of 1 at node 1
    assert df["n_open"].tolist() == [1, 1, 0]
    # node 0: pred->target 0 and 2; target->pred 0 -> chamfer 0.5*(1 + 0) = 0.5, hausdorff 2
    assert df["chamfer"].iloc[0] == pytest.approx(0.5) and df["hausdorff"].iloc[0] == pytest.approx(2.0)
    assert np.isnan(df["chamfer"].iloc[2]) and s["n_empty_pred"] == 1
    assert s["chamfer"] == pytest.approx(0.25) and s["hausdorff"] == pytest.approx(1.0)
    _, s2 = evaluate_heatmaps(maps, data, NMSConfig(threshold=1.0))
    assert np.isnan(s2["pct_open"])


def test_select_threshold_and_dist_window() -> None:
    """The threshold minimising |Δ| is found on a grid; dist_window limits suppression along distance."""
    data = synthetic_data(4, 2)
    maps = np.stack([data.heatmap[i] * 0.6 for i in range(len(data))])  # peaks 6.0
    best, table = select_threshold(maps, data, thresholds=(1.0, 5.0, 7.0))
    assert best in (1.0, 5.0) and table.set_index("threshold").loc[7.0, "abs_delta"] > 0
    hm = spike_map([(10, 0, 9.0), (10, 11, 8.0)])
    assert len(nms(hm, NMSConfig(threshold=1.0))) == 1
    assert len(nms(hm, NMSConfig(threshold=1.0, dist_window=3))) == 2


def test_train_config_from_profile() -> None:
    """The profile's predictor section and per-profile model sizes feed the training config."""
    from vlnrepro.config import load_profile

    cfg = PredictorTrainConfig.from_profile(load_profile("smoke"), rgb_dim=1280, depth_dim=256, epochs=1)
    assert cfg.epochs == 1 and cfg.batch_size == load_profile("smoke").predictor.batch_size
    assert cfg.model.rgb_dim == 1280 and cfg.model.hidden % cfg.model.n_heads == 0


def test_selection_by_val_chamfer_ignores_nan_epochs(tmp_path) -> None:
    """Epochs whose val Chamfer is NaN (nothing predicted) never win model selection."""
    rec = train_predictor(
        "transformer", synthetic_data(64, 0), synthetic_data(16, 1), small_cfg(epochs=5, select_metric="val_chamfer"),
        tmp_path / "c", seed=0, progress=False,
    )
    finite = [r["val_chamfer"] for r in rec["history"] if not math.isnan(r["val_chamfer"])]
    assert finite and rec["best_metric"] == pytest.approx(min(finite))
