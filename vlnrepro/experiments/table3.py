"""Table 3 end to end (paper Sec. 4.3): predictor data of the benchmark houses, training of the Baseline, U-Net and
Transformer predictors through the run cache, NMS-threshold calibration, the Table 3 metrics on train and
val-unseen nodes, the paper's claims, and the figures of notebook 03.

Splits. The profile's train houses are split (seeded) into *fit* houses, whose nodes train the predictors
(the "train" columns are measured on them, like the paper's "MP3D Train"), and held-out *calibration*
houses (``Table3Config.calib_fraction`` of them, at least one when there are >= 2 train houses), used to
pick the best epoch (validation MSE) and to calibrate each model's NMS score threshold
(``select_threshold``: the threshold minimising |Δ| on the calibration nodes). Val-unseen houses are only
evaluated. Per-model calibration: the networks regress heatmaps whose peak heights differ between
architectures, so one fixed threshold would favour one of them; the paper does not state its threshold.

Per node: the panorama features (frozen encoders, ``FeatureCache``) at a seeded random reference heading,
targets from the node's graph neighbours with obstacle rays from ``NavMesh.ray_free_distances``
("obstacle first"), %Open with ``NavMesh.unobstructed``.

Caches (all under ``<output_dir>/cache/``): houses and graphs (``vlnrepro.graphs.benchmark``), depth-encoder
weights (``encoders/``), panorama features (``features/``), the predictor data of each split and every training
run (``runs/``, ``RunCache`` keyed by the full spec: graphs, feature identity, target config, seeds, training
config and data fingerprints). Training checkpoints live in the run's folder, so a killed run resumes from
``last.pt``; a finished run is never repeated.
"""

from __future__ import annotations

import hashlib
import math
import time
import zlib
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
from torch import nn

from vlnrepro.config import EnvConfig, Profile, load_profile
from vlnrepro.environment.agent import R2R_AGENT, AgentConfig
from vlnrepro.environment.navmesh import NavMesh
from vlnrepro.experiments.cache import RunCache
from vlnrepro.experiments.claims import all_of, at_most, evaluate, greater, less
from vlnrepro.experiments.results import Claim
from vlnrepro.predictor.api import WaypointPredictor, load_model
from vlnrepro.predictor.data import FeatureFn, PredictorData, build_predictor_data
from vlnrepro.predictor.evaluate import evaluate_heatmaps, peaks_polar, select_threshold
from vlnrepro.predictor.geometry import ANGLE_BIN, DIST_BIN, SECTOR_OFFSET, polar_to_world
from vlnrepro.predictor.models import KINDS
from vlnrepro.predictor.nms import NMSConfig, nms
from vlnrepro.predictor.targets import TargetConfig, navmesh_ray_fn
from vlnrepro.predictor.train import PredictorTrainConfig, torch_threads, train_predictor

NOTEBOOK = "03_table3_waypoint_predictors"
DATA_FILE = "data.npz"
PIPELINE_VERSION = 1
MODEL_ROWS: dict[str, tuple[str, str]] = {  # kind -> (paper row, paper model name)
    "baseline": ("h", "Baseline (no Transformer)"),
    "unet": ("i", "U-Net"),
    "transformer": ("j", "Ours (Transformer)"),
}
EVAL_SPLITS: dict[str, str] = {"train": "fit", "unseen": "val_unseen"}  # table column prefix -> data split
METRICS = ("abs_delta", "pct_open", "chamfer", "hausdorff")
TABLE3_COLUMNS = ("row", "model") + tuple(f"{p}_{m}" for p in EVAL_SPLITS for m in METRICS)


@dataclass(frozen=True)
class Table3Config:
    """Everything of the Table 3 experiment that is not in the profile."""

    kinds: tuple[str, ...] = ("baseline", "unet", "transformer")
    target: TargetConfig = field(default_factory=TargetConfig)
    nms: NMSConfig = field(default_factory=NMSConfig)
    calibrate_threshold: bool = True  # per model, on the calibration houses (else nms.threshold / its default)
    thresholds: tuple[float, ...] = (-math.inf, *(float(t) for t in np.arange(0.0, 8.01, 0.25)))  # -inf: always max_peaks
    threshold_metric: str = "abs_delta"
    calib_fraction: float = 0.15  # share of the train houses held out for model selection + calibration
    random_heading: bool = True  # seeded uniform reference heading per node
    open_tolerance_pts: float = 2.0  # "as open as the baseline": %Open >= baseline - this
    distance_tolerance_m: float = 0.005  # "lower or equal" distances: <= baseline + this (equal at 2 decimals)
    num_threads: int = 1  # torch intra-op threads for the whole run (1: robust on a shared 2-core machine; 0 = leave as is)

    def __post_init__(self) -> None:
        """Validate model kinds and the calibration share."""
        bad = [k for k in self.kinds if k not in KINDS]
        if bad:
            raise ValueError(f"Table3Config.kinds: unknown {bad}; expected some of {KINDS}")
        if not 0.0 <= self.calib_fraction < 1.0:
            raise ValueError(f"Table3Config.calib_fraction must be in [0, 1), got {self.calib_fraction}")


# ------------------------------------------------------------------------------------------------ houses / sources
class Houses:
    """Scene, NavMesh and Renderer of each scene id, built on first use (renderers: only the latest few kept)."""

    def __init__(self, loader: Callable[[str], Any], agent: AgentConfig = R2R_AGENT, env_cfg: EnvConfig = EnvConfig(),
                 max_renderers: int = 1):
        self.loader, self.agent, self.env_cfg, self.max_renderers = loader, agent, env_cfg, max_renderers
        self._scenes: dict[str, Any] = {}
        self._navmeshes: dict[str, NavMesh] = {}
        self._renderers: OrderedDict[str, Any] = OrderedDict()

    def scene(self, scene_id: str) -> Any:
        """The Scene of an id."""
        if scene_id not in self._scenes:
            self._scenes[scene_id] = self.loader(scene_id)
        return self._scenes[scene_id]

    def navmesh(self, scene_id: str) -> NavMesh:
        """The NavMesh of a scene for the agent."""
        if scene_id not in self._navmeshes:
            self._navmeshes[scene_id] = NavMesh(self.scene(scene_id), self.agent, self.env_cfg.navmesh_cell)
        return self._navmeshes[scene_id]

    def renderer(self, scene_id: str) -> Any:
        """The panorama Renderer of a scene at the profile's resolution."""
        from vlnrepro.environment.renderer import Renderer, RenderConfig

        if scene_id not in self._renderers:
            self._renderers[scene_id] = Renderer(self.scene(scene_id), RenderConfig.from_env(self.env_cfg))
            while len(self._renderers) > max(self.max_renderers, 1):
                self._renderers.popitem(last=False)
        self._renderers.move_to_end(scene_id)
        return self._renderers[scene_id]

    def render_panorama(self, scene_id: str, position: np.ndarray, heading: float) -> dict[str, np.ndarray]:
        """RGB-D panorama at the agent's camera height."""
        return self.renderer(scene_id).render_panorama(position, heading, self.agent.camera_height)


@dataclass(frozen=True, eq=False)
class Table3Sources:
    """Inputs of the experiment: graphs per split ('fit', 'calib', 'val_unseen'), houses, and a feature function."""

    graphs: Mapping[str, Mapping[str, Any]]  # split -> scene id -> networkx graph (node attr 'position')
    houses: Houses
    feature_fn: FeatureFn  # (scene id, position, heading) -> {'rgb': (12, Drgb), 'depth': (12, Ddepth)}
    feature_id: str  # identity of the features (encoder version, render settings) for cache keys
    dims: Mapping[str, int]  # {'rgb': Drgb, 'depth': Ddepth}


def split_calibration(train_ids: Sequence[str], fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Seeded split of the train houses into (fit, calibration); calibration gets round(fraction*n) >= 1 when n >= 2."""
    ids = sorted(train_ids)
    n_cal = 0 if len(ids) < 2 or fraction <= 0 else min(len(ids) - 1, max(1, round(fraction * len(ids))))
    rng = np.random.default_rng([seed, zlib.crc32(b"table3-calibration")])
    cal = set(rng.choice(ids, size=n_cal, replace=False).tolist()) if n_cal else set()
    return [s for s in ids if s not in cal], [s for s in ids if s in cal]


def depth_encoder_path(cache_dir: str | Path, seed: int) -> Path:
    """Where the profile's pretrained depth encoder is kept under a cache folder."""
    return Path(cache_dir) / "encoders" / f"depth_encoder_seed{seed}.pt"


def profile_encoder(profile: Profile, cache_dir: str | Path, seed: int, scene_loader: Callable[[str], Any] | None = None) -> Any:
    """The frozen PanoramaEncoder of a profile: ImageNet RGB + depth ResNet pretrained on its train houses (cached)."""
    from vlnrepro.encoders import PanoramaEncoder, RGBEncoder, load_depth_encoder, pretrain_depth_encoder
    from vlnrepro.scenes import benchmark_scene_ids

    path = depth_encoder_path(cache_dir, seed)
    train_ids = benchmark_scene_ids(profile.scenes)["train"]
    record = pretrain_depth_encoder(profile, train_ids, path, seed, scene_loader=scene_loader,
                                    scene_cache_dir=Path(cache_dir) / "scenes")
    if not record.get("complete"):
        raise RuntimeError(f"{path}: depth-encoder pretraining did not complete ({record.get('steps')} steps)")
    return PanoramaEncoder(RGBEncoder(), load_depth_encoder(path))


def benchmark_sources(profile: Profile, cache_dir: str | Path, seed: int, cfg: Table3Config = Table3Config()) -> Table3Sources:
    """The profile's benchmark houses, constructed graphs, frozen encoders and cached panorama features."""
    from vlnrepro.encoders import FeatureCache, cached_panorama_features
    from vlnrepro.graphs.benchmark import benchmark_graphs, cache_key
    from vlnrepro.graphs.construction import ConstructionConfig
    from vlnrepro.graphs.synthesis import RawGraphConfig
    from vlnrepro.scenes import HouseConfig, benchmark_scene_ids, get_scene

    cache_dir = Path(cache_dir)
    graphs = benchmark_graphs(profile, cache_dir, seed)
    ids = benchmark_scene_ids(profile.scenes)
    fit, calib = split_calibration(ids["train"], cfg.calib_fraction, seed)
    by_split = {"fit": fit, "calib": calib, "val_unseen": sorted(ids["val_unseen"])}
    house_cfg = HouseConfig.from_profile(profile.scenes)
    houses = Houses(lambda sid: get_scene(sid, cache_dir / "scenes", house_cfg), R2R_AGENT, profile.env)
    encoder = profile_encoder(profile, cache_dir, seed, houses.scene)
    env = profile.env
    fcache = FeatureCache(cache_dir / "features", encoder.version, (env.rgb_res, env.depth_res), R2R_AGENT.camera_height)

    def feature_fn(scene_id: str, position: np.ndarray, heading: float) -> Mapping[str, np.ndarray]:
        return cached_panorama_features(fcache, encoder, lambda p, h: houses.render_panorama(scene_id, p, h), scene_id, position, heading)

    graph_key = cache_key(profile, seed, RawGraphConfig(), ConstructionConfig(), R2R_AGENT)
    feature_id = f"{encoder.version}|{fcache.context}|{asdict(env)}|graphs {graph_key}"
    return Table3Sources({s: {sid: graphs[sid]["habitat"] for sid in sids} for s, sids in by_split.items()},
                         houses, feature_fn, feature_id, encoder.dims)


# ------------------------------------------------------------------------------------------------ data
def graphs_fingerprint(graphs: Mapping[str, Any]) -> str:
    """Content hash of graphs: node ids, positions (mm) and edges, per scene."""
    h = hashlib.sha256()
    for sid in sorted(graphs):
        g = graphs[sid]
        h.update(f"#{sid}".encode())
        for n in sorted(g.nodes, key=str):
            h.update(f"|{n}:{np.round(np.asarray(g.nodes[n]['position'], float) * 1000).astype(int).tolist()}".encode())
        for a, b in sorted(tuple(sorted((str(a), str(b)))) for a, b in g.edges):
            h.update(f"|{a}-{b}".encode())
    return h.hexdigest()[:16]


def split_seed(seed: int, split: str) -> int:
    """Seed of a split's reference headings (distinct per split, stable across runs)."""
    return int(np.random.SeedSequence([seed, zlib.crc32(split.encode())]).generate_state(1)[0])


def split_data(sources: Table3Sources, split: str, cfg: Table3Config, runs: RunCache, seed: int,
               progress: bool = True) -> PredictorData | None:
    """Predictor data (features, targets) of every usable node of a split's graphs, via the run cache; None if empty."""
    graphs = sources.graphs.get(split, {})
    if not graphs:
        return None
    spec = {"what": "table3/predictor_data", "version": PIPELINE_VERSION, "split": split, "graphs": graphs_fingerprint(graphs),
            "features": sources.feature_id, "target": asdict(cfg.target), "random_heading": cfg.random_heading,
            "seed": split_seed(seed, split)}

    def run(run_dir: Path) -> dict[str, Any]:
        ray_fns = {sid: navmesh_ray_fn(sources.houses.navmesh(sid), cfg.target) for sid in graphs}
        data = build_predictor_data(graphs, sources.feature_fn, ray_fns, cfg.target, seed=spec["seed"],
                                    random_heading=cfg.random_heading, progress=progress)
        data.save(run_dir / DATA_FILE)
        return {"n_nodes": len(data), "scenes": sorted(graphs), "fingerprint": data.fingerprint()}

    runs.get_or_run(spec, run)
    return PredictorData.load(runs.run_dir(spec) / DATA_FILE)


# ------------------------------------------------------------------------------------------------ training
def run_spec(kind: str, train_cfg: PredictorTrainConfig, seed: int, fit: PredictorData, calib: PredictorData | None) -> dict[str, Any]:
    """Full spec of one training run (the RunCache key)."""
    return {"what": "table3/predictor_run", "version": PIPELINE_VERSION, "kind": kind, "train_cfg": asdict(train_cfg),
            "seed": seed, "train": fit.fingerprint(), "val": calib.fingerprint() if calib is not None else None}


def train_models(kinds: Sequence[str], fit: PredictorData, calib: PredictorData | None, train_cfg: PredictorTrainConfig,
                 runs: RunCache, seed: int, progress: bool = True) -> tuple[dict[str, nn.Module], dict[str, dict[str, Any]]]:
    """Train (or load) each kind: {kind: best model (eval mode)}, {kind: training record}."""
    models, records = {}, {}
    for kind in kinds:
        spec = run_spec(kind, train_cfg, seed, fit, calib)
        records[kind] = runs.get_or_run(spec, lambda d, k=kind: train_predictor(k, fit, calib, train_cfg, d, seed, progress=progress))
        models[kind], _, _ = load_model(runs.run_dir(spec) / "best.pt")
    return models, records


# ------------------------------------------------------------------------------------------------ evaluation
def calibrate(heatmaps: np.ndarray | None, data: PredictorData | None, cfg: Table3Config) -> tuple[NMSConfig, pd.DataFrame | None]:
    """NMS config with the calibrated threshold (or the configured one when calibration is off / impossible)."""
    if not cfg.calibrate_threshold or data is None or heatmaps is None:
        return cfg.nms, None
    best, table = select_threshold(heatmaps, data, cfg.nms, cfg.thresholds, cfg.threshold_metric)
    return replace(cfg.nms, threshold=best), table


def evaluate_models(models: Mapping[str, nn.Module], datasets: Mapping[str, PredictorData | None], houses: Houses,
                    cfg: Table3Config) -> dict[str, Any]:
    """Calibrate each model on 'calib', evaluate on the EVAL_SPLITS: nms configs, heatmaps, per-node frames, summaries."""
    out: dict[str, Any] = {"nms": {}, "calibration": {}, "heatmaps": {}, "per_node": {}, "summary": {}}
    for kind, model in models.items():
        pred = WaypointPredictor(model, cfg.nms)
        calib = datasets.get("calib")
        calib_hm = pred.heatmaps({"rgb": calib.rgb, "depth": calib.depth}) if calib is not None else None
        nms_cfg, table = calibrate(calib_hm, calib, cfg)
        out["nms"][kind], out["calibration"][kind] = nms_cfg, table
        for split in ["calib", *EVAL_SPLITS.values()]:
            data = datasets.get(split)
            if data is None:
                continue
            hm = calib_hm if split == "calib" else pred.heatmaps({"rgb": data.rgb, "depth": data.depth})
            unobstructed = {s: houses.navmesh(s).unobstructed for s in sorted(set(data.scene.tolist()))}
            df, summary = evaluate_heatmaps(hm, data, nms_cfg, unobstructed)
            out["heatmaps"][(kind, split)], out["per_node"][(kind, split)], out["summary"][(kind, split)] = hm, df, summary
    return out


def table3_frame(summaries: Mapping[tuple[str, str], Mapping[str, float]], nms_cfgs: Mapping[str, NMSConfig],
                 kinds: Sequence[str]) -> pd.DataFrame:
    """Our Table 3: the paper's columns (rows h, i, j), then signed deltas, thresholds and counts."""
    rows = []
    for kind in kinds:
        row: dict[str, Any] = {"row": MODEL_ROWS[kind][0], "model": MODEL_ROWS[kind][1]}
        for prefix, split in EVAL_SPLITS.items():
            s = summaries.get((kind, split), {})
            row.update({f"{prefix}_{m}": float(s.get(m, math.nan)) for m in METRICS})
        for prefix, split in EVAL_SPLITS.items():
            s = summaries.get((kind, split), {})
            row[f"{prefix}_signed_delta"] = float(s.get("signed_delta", math.nan))
            row[f"{prefix}_mean_pred"] = float(s.get("mean_pred", math.nan))
            row[f"{prefix}_mean_target"] = float(s.get("mean_target", math.nan))
            row[f"{prefix}_n_nodes"] = int(s.get("n_nodes", 0))
            row[f"{prefix}_n_empty_pred"] = int(s.get("n_empty_pred", 0))
        row["nms_threshold"] = float(nms_cfgs[kind].min_score)
        row["kind"] = kind
        rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------------------------ claims
def _metric(table: pd.DataFrame, kind: str, column: str) -> float:
    """One cell of our Table 3 by model kind."""
    sel = table.loc[table["kind"] == kind, column]
    if sel.empty:
        raise KeyError(f"Table 3 has no row for model {kind!r}")
    return float(sel.iloc[0])


def unet_claim(table: pd.DataFrame, prefix: str, label: str, cfg: Table3Config) -> Claim:
    """'U-Net is closest to the targets (lowest Chamfer and Hausdorff; ties within the tolerance count) but least open' on one split."""
    others = ("baseline", "transformer")
    m = lambda kind, metric: _metric(table, kind, f"{prefix}_{metric}")  # noqa: E731
    best = {metric: min(m(k, metric) for k in others) for metric in ("chamfer", "hausdorff", "pct_open")}
    dtol = cfg.distance_tolerance_m
    subs = [at_most(f"Chamfer U-Net <= min(others) + {dtol:g} [m]", m("unet", "chamfer"), best["chamfer"] + dtol,
                    f"{m('unet', 'chamfer'):.3f} vs {best['chamfer']:.3f}"),
            at_most(f"Hausdorff U-Net <= min(others) + {dtol:g} [m]", m("unet", "hausdorff"), best["hausdorff"] + dtol,
                    f"{m('unet', 'hausdorff'):.3f} vs {best['hausdorff']:.3f}"),
            less("%Open U-Net < min(others) [pts]", m("unet", "pct_open"), best["pct_open"])]
    return all_of(f"{label}: U-Net is closest to the targets (lowest Chamfer and Hausdorff) but least open (lowest %Open)", subs)


def transformer_claim(table: pd.DataFrame, prefix: str, label: str, cfg: Table3Config) -> Claim:
    """'Transformer as open as the baseline with lower or equal Chamfer and Hausdorff' on one split."""
    m = lambda kind, metric: _metric(table, kind, f"{prefix}_{metric}")  # noqa: E731
    tol, dtol = cfg.open_tolerance_pts, cfg.distance_tolerance_m
    subs = [greater(f"%Open Transformer > baseline - {tol:g} [pts]", m("transformer", "pct_open"), m("baseline", "pct_open") - tol,
                    f"{m('transformer', 'pct_open'):.2f} vs {m('baseline', 'pct_open'):.2f}"),
            at_most(f"Chamfer Transformer <= baseline + {dtol:g} [m]", m("transformer", "chamfer"), m("baseline", "chamfer") + dtol,
                    f"{m('transformer', 'chamfer'):.3f} vs {m('baseline', 'chamfer'):.3f}"),
            at_most(f"Hausdorff Transformer <= baseline + {dtol:g} [m]", m("transformer", "hausdorff"), m("baseline", "hausdorff") + dtol,
                    f"{m('transformer', 'hausdorff'):.3f} vs {m('baseline', 'hausdorff'):.3f}")]
    return all_of(f"{label}: Transformer as open as the baseline (%Open within {tol:g} pts or higher) "
                  f"with lower or equal Chamfer and Hausdorff", subs)


def table3_claims(table: pd.DataFrame, cfg: Table3Config = Table3Config()) -> list[Claim]:
    """The paper's two Table 3 claims on val-unseen and on train (a claim that cannot be computed is NOT held)."""
    checks: dict[str, Callable[[], Claim]] = {}
    for prefix, label in (("unseen", "val-unseen"), ("train", "train")):
        checks[f"{label}: U-Net closest but least open"] = lambda p=prefix, lb=label: unet_claim(table, p, lb, cfg)
        checks[f"{label}: Transformer as open as baseline, closer"] = lambda p=prefix, lb=label: transformer_claim(table, p, lb, cfg)
    return evaluate(checks)


# ------------------------------------------------------------------------------------------------ result + entry points
@dataclass(eq=False)
class Table3Result:
    """Everything the notebook shows: our table, claims, data, heatmaps, per-node metrics, training records."""

    table: pd.DataFrame
    claims: list[Claim]
    datasets: dict[str, PredictorData | None]
    models: dict[str, nn.Module]
    records: dict[str, dict[str, Any]]
    nms: dict[str, NMSConfig]
    calibration: dict[str, pd.DataFrame | None]
    heatmaps: dict[tuple[str, str], np.ndarray]
    per_node: dict[tuple[str, str], pd.DataFrame]
    sources: Table3Sources
    config: Table3Config
    timings: dict[str, float]

    def predictor(self, kind: str) -> WaypointPredictor:
        """A predictor of one kind with its calibrated NMS."""
        return WaypointPredictor(self.models[kind], self.nms[kind])

    def predicted_polar(self, kind: str, split: str, i: int) -> np.ndarray:
        """(P, 2) [angle, distance] of the waypoints predicted by `kind` at node i of `split`."""
        return peaks_polar(nms(self.heatmaps[(kind, split)][i], self.nms[kind]))

    def figures(self) -> dict[str, float]:
        """Headline numbers for figures.json (stable keys, e.g. 'unseen_chamfer_transformer')."""
        out: dict[str, float] = {}
        for _, r in self.table.iterrows():
            for prefix in EVAL_SPLITS:
                for m in (*METRICS, "signed_delta"):
                    out[f"{prefix}_{m}_{r['kind']}"] = float(r[f"{prefix}_{m}"])
            out[f"nms_threshold_{r['kind']}"] = float(r["nms_threshold"])
            out[f"best_epoch_{r['kind']}"] = float(self.records[r["kind"]].get("best_epoch") or 0)
        for split, data in self.datasets.items():
            out[f"n_nodes_{split}"] = float(len(data)) if data is not None else 0.0
        out.update({f"seconds_{k}": float(v) for k, v in self.timings.items()})
        return out


def run_table3(sources: Table3Sources, train_cfg: PredictorTrainConfig, cache_dir: str | Path, seed: int,
               cfg: Table3Config = Table3Config(), progress: bool = True) -> Table3Result:
    """The experiment on given sources: data per split, training of cfg.kinds, calibration, evaluation, table, claims."""
    with torch_threads(cfg.num_threads):
        return _run_table3(sources, train_cfg, cache_dir, seed, cfg, progress)


def _run_table3(sources: Table3Sources, train_cfg: PredictorTrainConfig, cache_dir: str | Path, seed: int,
                cfg: Table3Config, progress: bool) -> Table3Result:
    """Body of run_table3 (see there)."""
    runs = RunCache(Path(cache_dir) / "runs")
    timings: dict[str, float] = {}
    datasets: dict[str, PredictorData | None] = {}
    for split in ("fit", "calib", "val_unseen"):
        t = time.perf_counter()
        datasets[split] = split_data(sources, split, cfg, runs, seed, progress)
        timings[f"data_{split}"] = time.perf_counter() - t
    if datasets["fit"] is None:
        raise ValueError("run_table3: no training graphs (sources.graphs['fit'] is empty)")
    t = time.perf_counter()
    models, records = train_models(cfg.kinds, datasets["fit"], datasets["calib"], train_cfg, runs, seed, progress)
    timings["train_call"] = time.perf_counter() - t
    timings.update({f"train_{k}": float(r.get("train_seconds", 0.0)) for k, r in records.items()})
    t = time.perf_counter()
    ev = evaluate_models(models, datasets, sources.houses, cfg)
    timings["evaluate"] = time.perf_counter() - t
    table = table3_frame(ev["summary"], ev["nms"], cfg.kinds)
    claims = table3_claims(table, cfg)
    return Table3Result(table, claims, datasets, models, records, ev["nms"], ev["calibration"], ev["heatmaps"],
                        ev["per_node"], sources, cfg, timings)


def table3(profile: Profile | str, data_root: str | Path, output_dir: str | Path, seed: int,
           cfg: Table3Config = Table3Config(), progress: bool = True) -> Table3Result:
    """Table 3 on the profile's benchmark houses (caches under <output_dir>/cache). data_root is unused: the
    benchmark is procedural (kept for the notebooks' uniform signature)."""
    del data_root
    prof = load_profile(profile) if isinstance(profile, str) else profile
    cache_dir = Path(output_dir) / "cache"
    t = time.perf_counter()
    with torch_threads(cfg.num_threads):
        sources = benchmark_sources(prof, cache_dir, seed, cfg)
    t_sources = time.perf_counter() - t
    train_cfg = PredictorTrainConfig.from_profile(prof, sources.dims["rgb"], sources.dims["depth"])
    result = run_table3(sources, train_cfg, cache_dir, seed, cfg, progress)
    result.timings = {"sources": t_sources, **result.timings}
    return result


def table_notes(result: Table3Result) -> str:
    """How our Table 3 was made (for the notebook / REPRODUCE.md)."""
    d = result.datasets
    n = {k: (len(v) if v is not None else 0) for k, v in d.items()}
    houses = {k: len(result.sources.graphs.get(k, {})) for k in d}
    thr = ", ".join(f"{MODEL_ROWS[k][1]} {c.min_score:g}" for k, c in result.nms.items())
    how = ("calibrated per model on the calibration houses (minimising |Δ|)" if result.config.calibrate_threshold and d["calib"] is not None
           else "fixed")
    return (f"Train columns: {n['fit']} nodes of {houses['fit']} fit houses; val-unseen: {n['val_unseen']} nodes of "
            f"{houses['val_unseen']} houses; {n['calib']} nodes of {houses['calib']} held-out train houses select the epoch "
            f"(val MSE) and the NMS threshold. NMS: clean variant, <= {result.config.nms.max_peaks} peaks, "
            f"+-{result.config.nms.angle_window * 3} deg window; score threshold {how}: {thr}. %Open: straight path unobstructed "
            f"for the R2R agent (NavMesh.unobstructed). Distances in metres, horizontal plane, bin-centre predictions.")


# ------------------------------------------------------------------------------------------------ figures
def example_nodes(data: PredictorData, n: int, seed: int) -> np.ndarray:
    """Seeded choice of n node indices (preferring nodes with >= 2 targets)."""
    rng = np.random.default_rng([seed, zlib.crc32(b"table3-examples")])
    pool = np.flatnonzero(data.n_targets >= 2)
    pool = pool if len(pool) >= n else np.arange(len(data))
    return np.sort(rng.choice(pool, size=min(n, len(pool)), replace=False))


MODEL_STYLE = {"baseline": ("tab:blue", "^"), "unet": ("tab:orange", "s"), "transformer": ("tab:red", "X")}


def plot_topdown_waypoints(ax: Any, result: Table3Result, split: str, i: int, radius: float = 3.6) -> Any:
    """Top-down map around node i of a split: targets (green) and each model's predictions (hollow = blocked)."""
    from vlnrepro.scenes.plot import draw_topdown

    data = result.datasets[split]
    sid, pos, heading = str(data.scene[i]), data.position[i], float(data.heading[i])
    nav = result.sources.houses.navmesh(sid)
    draw_topdown(result.sources.houses.scene(sid), ax, labels=False)
    overlay = np.zeros(nav.shape + (4,), np.float32)
    overlay[~nav.navigable] = (0.1, 0.1, 0.1, 0.45)
    ax.imshow(overlay, extent=nav.extent, zorder=6, interpolation="nearest")
    tgt = data.neighbour_polar(i)
    tw = polar_to_world(pos, heading, tgt[:, 0], tgt[:, 1]).reshape(-1, 3)
    for w in tw:
        ax.plot([pos[0], w[0]], [pos[2], w[2]], color="green", lw=1.5, zorder=7)
    ax.scatter(tw[:, 0], tw[:, 2], s=90, c="limegreen", edgecolors="darkgreen", zorder=8, label="target")
    for kind in result.models:
        pred = result.predicted_polar(kind, split, i)
        pw = polar_to_world(pos, heading, pred[:, 0], pred[:, 1]).reshape(-1, 3)
        ok = np.array([nav.unobstructed(pos, w) for w in pw], bool)
        color, marker = MODEL_STYLE[kind]
        ax.scatter(pw[ok, 0], pw[ok, 2], s=60, c=color, marker=marker, zorder=9, label=f"{MODEL_ROWS[kind][1]}")
        ax.scatter(pw[~ok, 0], pw[~ok, 2], s=60, facecolors="none", edgecolors=color, marker=marker, zorder=9)
    fwd = np.array([-math.sin(heading), -math.cos(heading)]) * 0.6
    ax.annotate("", xy=(pos[0] + fwd[0], pos[2] + fwd[1]), xytext=(pos[0], pos[2]), zorder=10,
                arrowprops={"arrowstyle": "->", "color": "black", "lw": 2})
    ax.scatter([pos[0]], [pos[2]], s=120, c="black", marker="*", zorder=10)
    ax.set_xlim(pos[0] - radius, pos[0] + radius)
    ax.set_ylim(pos[2] + radius, pos[2] - radius)
    ax.set_title(f"{sid} node {data.node[i]}", fontsize=9)
    return ax


def panorama_strip(rgb: np.ndarray, hfov_deg: float = 90.0) -> np.ndarray:
    """(12, H, W, 3) views -> (H, 12*w, 3) 360-degree strip, linear in angle, from -15 deg (left) clockwise."""
    n, h, w_img = rgb.shape[:3]
    step = 360.0 / n
    w = max(1, int(round(w_img * step / hfov_deg)))
    theta = np.radians((np.arange(w) + 0.5) / w * step - step / 2)
    cols = (w_img / 2 + np.tan(theta) / math.tan(math.radians(hfov_deg) / 2) * (w_img / 2)).astype(int).clip(0, w_img - 1)
    return np.concatenate([rgb[v][:, cols] for v in range(n)], axis=1)


def strip_degrees(angle: np.ndarray) -> np.ndarray:
    """Relative clockwise angles (rad) -> strip abscissa in degrees, in [-15, 345)."""
    deg = np.degrees(np.asarray(angle, float)) % 360.0
    return np.where(deg >= 360.0 - SECTOR_OFFSET * math.degrees(ANGLE_BIN), deg - 360.0, deg)


def plot_panorama_waypoints(axes: Sequence[Any], result: Table3Result, split: str, i: int, kind: str = "transformer",
                            res: int = 96) -> Sequence[Any]:
    """Three rows: the node's panorama with target / predicted angle markers, the target heatmap, the predicted heatmap."""
    from vlnrepro.environment.renderer import Renderer, RenderConfig

    data, houses = result.datasets[split], result.sources.houses
    sid, pos, heading = str(data.scene[i]), data.position[i], float(data.heading[i])
    rend = Renderer(houses.scene(sid), RenderConfig.from_env(houses.env_cfg, rgb_res=res, depth_res=res))
    strip = panorama_strip(rend.render_panorama(pos, heading, houses.agent.camera_height)["rgb"], houses.env_cfg.hfov_deg)
    half = SECTOR_OFFSET * math.degrees(ANGLE_BIN)
    axes[0].imshow(strip, extent=(-half, 360 - half, strip.shape[0], 0), aspect="auto")
    tgt, pred = data.neighbour_polar(i), result.predicted_polar(kind, split, i)
    for pts, color, label, y in ((tgt, "lime", "target", 0.12), (pred, "red", MODEL_ROWS[kind][1], 0.88)):
        for a, d in pts:
            x = float(strip_degrees(a))
            axes[0].axvline(x, color=color, lw=2, alpha=0.9)
            axes[0].text(x, strip.shape[0] * y, f"{d:.2f} m", color=color, fontsize=7, ha="center",
                         bbox={"facecolor": "black", "alpha": 0.5, "pad": 1})
        axes[0].plot([], [], color=color, lw=2, label=label)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[0].set_title(f"{sid} node {data.node[i]}: panorama (view 0 = heading at 0 deg, clockwise)", fontsize=9)
    extent = (-half - 1.5, 360 - half - 1.5, (data.heatmap.shape[2] + 0.5) * DIST_BIN, 0.5 * DIST_BIN)
    maps = ((data.heatmap[i], "target heatmap"), (result.heatmaps[(kind, split)][i], f"{MODEL_ROWS[kind][1]} heatmap"))
    for ax, (hm, title) in zip(axes[1:], maps):
        top = max(float(hm.max()), 1e-6)  # own colour scale: regressed peaks are far below the target peak
        ax.imshow(np.roll(hm, SECTOR_OFFSET, axis=0).T, extent=extent, aspect="auto", cmap="magma", vmin=0, vmax=top)
        ax.scatter(strip_degrees(tgt[:, 0]), tgt[:, 1], s=40, facecolors="none", edgecolors="lime", label="target")
        ax.scatter(strip_degrees(pred[:, 0]), pred[:, 1], s=40, c="red", marker="x", label="predicted")
        ax.set_ylabel("distance (m)")
        ax.set_title(f"{title} (colour scale 0 to {top:.2f})", fontsize=9)
    axes[-1].set_xlabel("relative angle, clockwise (deg)")
    axes[-1].legend(loc="upper right", fontsize=7)
    return axes


def plot_training_curves(ax: Any, records: Mapping[str, Mapping[str, Any]]) -> Any:
    """Train (solid) and calibration-house validation (dashed) MSE per epoch of each model."""
    for kind, rec in records.items():
        hist = rec.get("history", [])
        ep = [h["epoch"] + 1 for h in hist]
        color = MODEL_STYLE.get(kind, ("black", "o"))[0]
        ax.plot(ep, [h["train_loss"] for h in hist], "-o", color=color, ms=3, label=f"{MODEL_ROWS[kind][1]} train")
        if hist and "val_loss" in hist[0]:
            ax.plot(ep, [h["val_loss"] for h in hist], "--", color=color, label=f"{MODEL_ROWS[kind][1]} val (calib houses)")
        if rec.get("best_epoch") is not None and hist and "val_loss" in hist[0]:
            b = int(rec["best_epoch"])
            ax.scatter([b + 1], [hist[b]["val_loss"]], s=60, facecolors="none", edgecolors=color)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    return ax
