"""Tests of the Table 3 pipeline on a tiny stand-in: box-room graphs, random-projection features, 1 epoch."""

from __future__ import annotations

import itertools
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from vlnrepro.config import EnvConfig  # noqa: E402
from vlnrepro.experiments import RunCache, paper_table  # noqa: E402
from vlnrepro.predictor import PredictorModelConfig, PredictorTrainConfig, sector_bins  # noqa: E402
from vlnrepro.experiments import table3 as pipeline  # noqa: E402
from vlnrepro.experiments import table3_jobs as jobs  # noqa: E402
from vlnrepro.predictor.geometry import ray_world_headings  # noqa: E402
from vlnrepro.experiments.table3 import (  # noqa: E402
    TABLE3_COLUMNS,
    Houses,
    Table3Config,
    Table3Sources,
    panorama_strip,
    run_table3,
    split_calibration,
    strip_degrees,
    table3_claims,
    train_models,
)
from vlnrepro.scenes import box_room  # noqa: E402

TINY = PredictorModelConfig(rgb_dim=8, depth_dim=6, proj_dim=12, hidden=12, n_layers=1, n_heads=3, ff_dim=24,
                            mlp_hidden=16, unet_in=4, unet_channels=(4, 8, 8))
TRAIN = PredictorTrainConfig(epochs=1, batch_size=8, lr=1e-3, model=TINY)
CFG = Table3Config(thresholds=(-1e9, 3.0))  # an untrained net peaks low: the first keeps every NMS peak
ENV = EnvConfig(rgb_res=16, depth_res=16)




def room(scene_id: str):
    """A 5 x 5 m room with one box obstacle (same geometry for every id)."""
    return box_room(5.0, 5.0, obstacles=[((2.0, 0.0, 2.0), (3.0, 1.0, 3.0))], scene_id=scene_id)


def navigable_graph(navmesh, n: int, seed: int) -> nx.Graph:
    """Navigable points joined when 0.5-3 m apart and the straight path is unobstructed."""
    pts = navmesh.sample_navigable(np.random.default_rng(seed), n)
    g = nx.Graph()
    for i, p in enumerate(pts):
        g.add_node(str(i), position=np.asarray(p, float))
    for i, j in itertools.combinations(range(n), 2):
        d = float(np.hypot(*(pts[i] - pts[j])[[0, 2]]))
        if 0.5 <= d <= 3.0 and navmesh.unobstructed(pts[i], pts[j]):
            g.add_edge(str(i), str(j), weight=d)
    return g


def standin_sources(n_nodes: int = 8) -> Table3Sources:
    """Three graphs of the same box room (fit / calib / val_unseen) and ray-projection features."""
    houses = Houses(room, env_cfg=ENV)
    ids = {"fit": "boxfit", "calib": "boxcal", "val_unseen": "boxval"}
    graphs = {split: {sid: navigable_graph(houses.navmesh(sid), n_nodes, seed)} for seed, (split, sid) in enumerate(ids.items())}
    rng = np.random.default_rng(0)
    proj = {"rgb": rng.normal(size=(10, 8)), "depth": rng.normal(size=(10, 6))}

    def feature_fn(scene_id, position, heading):
        free = houses.navmesh(scene_id).ray_free_distances(position, ray_world_headings(heading))
        sectors = np.stack([free[sector_bins(v)] for v in range(12)])  # (12, 10)
        return {k: np.tanh(sectors @ p).astype(np.float32) for k, p in proj.items()}

    return Table3Sources(graphs, houses, feature_fn, "ray-projection-v1", {"rgb": 8, "depth": 6})


@pytest.fixture(scope="module")
def sources() -> Table3Sources:
    return standin_sources()


def test_pipeline_end_to_end_then_fully_cached(sources, tmp_path, monkeypatch) -> None:
    result = run_table3(sources, TRAIN, tmp_path, seed=0, cfg=CFG, progress=False, seeds=[0, 1])
    table = result.table
    paper_cols = [c for c in table.columns if c in TABLE3_COLUMNS]
    assert paper_cols == list(TABLE3_COLUMNS)
    for col in TABLE3_COLUMNS[2:]:  # each metric has its std over seeds right beside it
        i = list(table.columns).index(col)
        assert table.columns[i + 1] == col + "_std"
        assert np.all(np.isfinite(table[col + "_std"].to_numpy(float))), col
    assert (table["seeds"] == 2).all() and (table["unseen_houses"] == 1).all()
    assert (table["train_nodes"] == len(result.datasets["fit"])).all()
    assert set(result.seed_records) == {(k, s) for k in ("baseline", "unet", "transformer") for s in (0, 1)}
    assert all(c.verdict() in ("held", "not held", "inconclusive") and c.ci95 is not None for c in result.claims)
    assert all(c.held == (c.verdict() == "held") for c in result.claims)
    assert list(table["row"]) == ["h", "i", "j"]
    assert list(table["model"]) == list(paper_table("table3")["model"])
    for col in TABLE3_COLUMNS[2:] + ("train_signed_delta", "unseen_signed_delta"):
        assert np.all(np.isfinite(table[col].to_numpy(float))), col
    assert ((table["train_pct_open"] >= 0) & (table["train_pct_open"] <= 100)).all()
    assert set(table["nms_threshold"]) <= {-1e9, 3.0}
    assert (table["unseen_n_nodes"] == len(result.datasets["val_unseen"])).all()
    assert len(result.claims) == 4 and all(isinstance(c.held, bool) for c in result.claims)
    assert all(np.isfinite(c.margin) for c in result.claims)
    assert {c.id for c in result.claims} == {"T3.unet.unseen", "T3.transformer.unseen", "T3.unet.train", "T3.transformer.train"}
    assert result.figures()["unseen_chamfer_transformer"] == pytest.approx(table.loc[2, "unseen_chamfer"])
    for kind, rec in result.records.items():
        assert rec["epochs_done"] == 1 and rec["kind"] == kind

    calls = {"train": 0, "data": 0}

    def counting(name, fn):
        def wrapped(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)
        return wrapped

    monkeypatch.setattr(pipeline, "train_predictor", counting("train", pipeline.train_predictor))
    monkeypatch.setattr(jobs, "build_predictor_data", counting("data", jobs.build_predictor_data))
    again = run_table3(sources, TRAIN, tmp_path, seed=0, cfg=CFG, progress=False, seeds=[0, 1])
    assert calls == {"train": 0, "data": 0}
    pd.testing.assert_frame_equal(again.table, table)

    # the agents' predictor: the predictor-only path reuses the notebook's cache entries and exports the same files
    nb = pipeline.export_agent_predictor(result, tmp_path / "nb")
    only = pipeline.train_agent_predictor(sources, TRAIN, tmp_path, 0, tmp_path / "only", CFG, progress=False)
    assert calls == {"train": 0, "data": 0}
    fresh = pipeline.train_agent_predictor(sources, TRAIN, tmp_path / "cold", 0, tmp_path / "fresh", CFG, progress=False)
    assert calls == {"train": 1, "data": 2}  # from scratch: the fit and calib houses (not val-unseen), one training run
    info = lambda folder: {k: v for k, v in json.loads((folder / "predictor.json").read_text()).items()  # noqa: E731
                           if k != "model_sha256"}  # a digest of the file, whose zip records carry the temp file's name
    weights = torch.load(nb / "predictor.pt", weights_only=False)
    for folder in (only, fresh):
        assert info(folder) == info(nb)
        other = torch.load(folder / "predictor.pt", weights_only=False)
        assert other["model_cfg"] == weights["model_cfg"] and other["kind"] == weights["kind"] == "transformer"
        assert all(torch.equal(other["state_dict"][k], v) for k, v in weights["state_dict"].items())

    fig, axes = plt.subplots(5, 1, figsize=(6, 12))
    pipeline.plot_topdown_waypoints(axes[0], result, "val_unseen", 0)
    pipeline.plot_panorama_waypoints(axes[1:4], result, "val_unseen", 0, res=16)
    pipeline.plot_training_curves(axes[4], result.records)
    plt.close(fig)


def test_killed_training_run_resumes_from_last_checkpoint(sources, tmp_path) -> None:
    runs = RunCache(tmp_path / "runs")
    fit = pipeline.split_data(sources, "fit", CFG, runs, 0, progress=False)
    calib = pipeline.split_data(sources, "calib", CFG, runs, 0, progress=False)
    cfg2 = PredictorTrainConfig(epochs=2, batch_size=8, lr=1e-3, model=TINY)
    spec = pipeline.run_spec("baseline", cfg2, 0, fit, calib)

    def killed(run_dir):
        pipeline.train_predictor("baseline", fit, calib, cfg2, run_dir, 0, stop_after=1, progress=False)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runs.get_or_run(spec, killed)
    first = torch.load(runs.run_dir(spec) / "last.pt", weights_only=False)["state"]["history"]
    assert len(first) == 1 and not runs.has(spec)
    _, records = train_models(["baseline"], fit, calib, cfg2, runs, 0, progress=False)
    hist = records["baseline"]["history"]
    assert records["baseline"]["epochs_done"] == 2 and hist[0] == first[0]


def test_split_calibration_is_seeded_and_disjoint() -> None:
    ids = [f"bench_train_{i:03d}" for i in range(24)]
    fit, cal = split_calibration(ids, 0.15, 0)
    assert len(cal) == 4 and not set(fit) & set(cal) and sorted(fit + cal) == ids
    assert split_calibration(ids, 0.15, 0) == (fit, cal) and split_calibration(ids, 0.15, 1) != (fit, cal)
    assert split_calibration(ids[:2], 0.15, 0)[1] != [] and split_calibration(ids[:1], 0.15, 0) == (ids[:1], [])


def paper_like(**changes: float) -> pd.DataFrame:
    """The paper's Table 3 with our 'kind' column (and optional cell changes 'kind__column')."""
    t = paper_table("table3").copy()
    t["kind"] = ["baseline", "unet", "transformer"]
    for key, value in changes.items():
        kind, col = key.split("__")
        t.loc[t["kind"] == kind, col] = value
    return t


def test_claims_hold_on_the_papers_numbers_and_fail_honestly() -> None:
    claims = table3_claims(paper_like())
    assert [c.held for c in claims] == [True, True, True, True], [c.detail for c in claims]
    # U-Net no longer least open on val-unseen; Transformer 3 points less open than the baseline on train
    broken = table3_claims(paper_like(unet__unseen_pct_open=85.0, transformer__train_pct_open=78.7))
    assert [c.held for c in broken] == [False, True, True, False]
    assert broken[0].margin < 0 and broken[3].margin == pytest.approx(78.7 - 81.73 + 2.0)
    missing = table3_claims(paper_like().iloc[:2])  # no Transformer row: not computable -> NOT held
    assert not missing[1].held and math.isnan(missing[1].margin)


def test_panorama_strip_is_linear_in_angle() -> None:
    rgb = np.zeros((12, 8, 60, 3), np.uint8)
    for v in range(12):
        rgb[v, :, :, 0] = v
    strip = panorama_strip(rgb)
    assert strip.shape == (8, 12 * 20, 3)
    assert np.array_equal(strip[0, ::20, 0], np.arange(12))
    assert np.allclose(strip_degrees(np.radians([0.0, 10.0, 344.0, 346.0, 359.0])), [0.0, 10.0, 344.0, -14.0, -1.0])
