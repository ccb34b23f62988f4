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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
from torch import nn
from tqdm.auto import tqdm

from vlnrepro.encoders.features import FEATURES_BEHAVIOUR
from vlnrepro.config import Profile, load_profile
from vlnrepro.environment.agent import R2R_AGENT
from vlnrepro.encoders.profile import depth_encoder_path, profile_encoder  # noqa: F401 (re-exported)
from vlnrepro.environment.houses import Houses
from vlnrepro.experiments.cache import RunCache
from vlnrepro.experiments.table3_jobs import (build_house_data, concat_split, graph_fingerprint, house_data_spec, run_parallel,
                                              split_data_path, train_job, train_spec)
from vlnrepro.experiments.claims import all_of, at_most, bootstrap_claim, evaluate, greater, less
from vlnrepro.experiments.results import Claim
from vlnrepro.predictor.api import WaypointPredictor, load_model
from vlnrepro.predictor.data import FeatureFn, PredictorData, build_predictor_data  # noqa: F401 (tests patch it)
from vlnrepro.predictor.evaluate import evaluate_heatmaps, peaks_polar, select_threshold
from vlnrepro.predictor.geometry import ANGLE_BIN, DIST_BIN, SECTOR_OFFSET, polar_to_world
from vlnrepro.predictor.models import KINDS, PredictorModelConfig
from vlnrepro.predictor.nms import NMSConfig, nms
from vlnrepro.predictor.targets import TargetConfig
from vlnrepro.predictor.train import PredictorTrainConfig, torch_threads, train_predictor
from vlnrepro.stats import bootstrap_all, ratio

NOTEBOOK = "03_table3_waypoint_predictors"
DATA_FILE = "data.npz"
PIPELINE_VERSION = 2  # this module's own data logic (split and seed choices); library code by its behaviour versions (predictor.data / train / api)
MODEL_ROWS: dict[str, tuple[str, str]] = {  # kind -> (paper row, paper model name)
    "baseline": ("h", "Baseline (no Transformer)"),
    "unet": ("i", "U-Net"),
    "transformer": ("j", "Ours (Transformer)"),
}
EVAL_SPLITS: dict[str, str] = {"train": "fit", "unseen": "val_unseen"}  # table column prefix -> data split
METRICS = ("abs_delta", "pct_open", "chamfer", "hausdorff")
TABLE3_COLUMNS = ("row", "model") + tuple(f"{p}_{m}" for p in EVAL_SPLITS for m in METRICS)
STD_SUFFIX = "_std"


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
    max_calib_houses: int = 24  # cap on the calibration houses (0 = no cap)
    train_eval_nodes: int = 3000  # the "train" columns on the nodes of seeded whole fit houses, >= this many (0 = all)
    n_resamples: int = 10_000  # paired bootstrap of the claims (docs/experiments.md §6)

    def __post_init__(self) -> None:
        """Validate model kinds and the calibration share."""
        bad = [k for k in self.kinds if k not in KINDS]
        if bad:
            raise ValueError(f"Table3Config.kinds: unknown {bad}; expected some of {KINDS}")
        if not 0.0 <= self.calib_fraction < 1.0:
            raise ValueError(f"Table3Config.calib_fraction must be in [0, 1), got {self.calib_fraction}")


# ------------------------------------------------------------------------------------------------ sources
@dataclass(frozen=True, eq=False)
class Table3Sources:
    """Inputs of the experiment: graphs per split ('fit', 'calib', 'val_unseen'), houses, and a feature function."""

    graphs: Mapping[str, Mapping[str, Any]]  # split -> scene id -> networkx graph (node attr 'position')
    houses: Houses
    feature_fn: FeatureFn  # (scene id, position, heading) -> {'rgb': (12, Drgb), 'depth': (12, Ddepth)}
    feature_id: str  # identity of the features (encoder version, render settings) for cache keys
    dims: Mapping[str, int]  # {'rgb': Drgb, 'depth': Ddepth}
    recipe: tuple[Any, ...] | None = None  # (profile, cache_dir, seed, cfg): rebuilds these sources in a worker process
    workers: int = 1  # processes for data and training when a recipe is set


def split_calibration(train_ids: Sequence[str], fraction: float, seed: int, max_houses: int = 0) -> tuple[list[str], list[str]]:
    """Seeded split of the train houses into (fit, calibration); calibration gets round(fraction*n) >= 1 when n >= 2
    (at most max_houses when > 0)."""
    ids = sorted(train_ids)
    n_cal = 0 if len(ids) < 2 or fraction <= 0 else min(len(ids) - 1, max(1, round(fraction * len(ids))))
    n_cal = min(n_cal, max_houses) if max_houses > 0 else n_cal
    rng = np.random.default_rng([seed, zlib.crc32(b"table3-calibration")])
    cal = set(rng.choice(ids, size=n_cal, replace=False).tolist()) if n_cal else set()
    return [s for s in ids if s not in cal], [s for s in ids if s in cal]


def benchmark_sources(profile: Profile, cache_dir: str | Path, seed: int, cfg: Table3Config = Table3Config()) -> Table3Sources:
    """The profile's benchmark houses (+ predictor-only train houses), constructed graphs, frozen encoders, cached features."""
    from vlnrepro.encoders import FeatureCache, cached_panorama_features
    from vlnrepro.graphs.benchmark import benchmark_graphs, cache_key
    from vlnrepro.graphs.construction import ConstructionConfig
    from vlnrepro.graphs.synthesis import RawGraphConfig
    from vlnrepro.scenes import HouseConfig, benchmark_scene_ids, get_scene
    from vlnrepro.scenes.benchmark import predictor_train_ids

    cache_dir = Path(cache_dir)
    pool = predictor_train_ids(profile.scenes, profile.predictor.train_houses)
    unseen = sorted(benchmark_scene_ids(profile.scenes)["val_unseen"])
    workers = max(1, profile.predictor.workers)
    graphs = benchmark_graphs(profile, cache_dir, seed, scene_ids={"train": pool, "val_unseen": unseen}, workers=workers)
    fit, calib = split_calibration(pool, cfg.calib_fraction, seed, cfg.max_calib_houses)
    by_split = {"fit": fit, "calib": calib, "val_unseen": unseen}
    house_cfg = HouseConfig.from_profile(profile.scenes)
    houses = Houses(lambda sid: get_scene(sid, cache_dir / "scenes", house_cfg), R2R_AGENT, profile.env)
    encoder = profile_encoder(profile, cache_dir, seed, houses.scene)
    env = profile.env
    render_code = f"features-{FEATURES_BEHAVIOUR}"  # folder of the render + encode cache (behaviour, not source)
    fcache = FeatureCache(cache_dir / "features" / render_code, encoder.version, (env.rgb_res, env.depth_res), R2R_AGENT.camera_height)

    def feature_fn(scene_id: str, position: np.ndarray, heading: float) -> Mapping[str, np.ndarray]:
        return cached_panorama_features(fcache, encoder, lambda p, h: houses.render_panorama(scene_id, p, h), scene_id, position, heading)

    graph_key = cache_key(profile, seed, RawGraphConfig(), ConstructionConfig(), R2R_AGENT)
    feature_id = f"{encoder.version}|{fcache.context}|{asdict(env)}|graphs {graph_key}|code {render_code}"
    return Table3Sources({s: {sid: graphs[sid]["habitat"] for sid in sids} for s, sids in by_split.items()},
                         houses, feature_fn, feature_id, encoder.dims, (profile, str(cache_dir), seed, cfg), workers)


FEATURE_CODE = ("vlnrepro.encoders.features", "vlnrepro.encoders.rgb", "vlnrepro.encoders.depth", "vlnrepro.environment.renderer")  # provenance


# ------------------------------------------------------------------------------------------------ data
def graphs_fingerprint(graphs: Mapping[str, Any]) -> str:
    """Content hash of graphs: node ids, positions (mm) and edges, per scene."""
    h = hashlib.sha256()
    for sid in sorted(graphs):
        h.update(f"#{sid}:{graph_fingerprint(graphs[sid])}".encode())
    return h.hexdigest()[:16]


def split_seed(seed: int, split: str) -> int:
    """Seed of a split's reference headings (distinct per split, stable across runs)."""
    return int(np.random.SeedSequence([seed, zlib.crc32(split.encode())]).generate_state(1)[0])


_WORKER: dict[str, Table3Sources] = {}  # a worker process's own sources (set by _init_worker; empty in the notebook)


def _init_worker(recipe: tuple[Any, ...]) -> None:
    """Worker-process initializer: rebuild the sources from their recipe (all parts come from the caches)."""
    import torch

    torch.set_num_threads(1)
    profile, cache_dir, seed, cfg = recipe
    _WORKER["sources"] = benchmark_sources(profile, cache_dir, seed, cfg)


def _house_job(scene_id: str, split: str, runs_root: str) -> None:
    """Worker job: one house's predictor data into the run cache."""
    src = _WORKER["sources"]
    _house_data(src, split, scene_id, src.recipe[3], RunCache(runs_root), src.recipe[2])


def _house_data(sources: Table3Sources, split: str, sid: str, cfg: Table3Config, runs: RunCache, seed: int) -> PredictorData | None:
    """One house's data (cached)."""
    graph = sources.graphs[split][sid]
    return build_house_data(sid, graph, sources.feature_fn, sources.houses.navmesh(sid), cfg.target, cfg.random_heading,
                            seed, runs, sources.feature_id)


def _house_specs(sources: Table3Sources, split: str, cfg: Table3Config, seed: int) -> list[dict[str, Any]]:
    """Specs of a split's houses, in id order."""
    graphs = sources.graphs.get(split, {})
    return [house_data_spec(sid, graphs[sid], sources.feature_id, cfg.target, cfg.random_heading, seed) for sid in sorted(graphs)]


def split_data(sources: Table3Sources, split: str, cfg: Table3Config, runs: RunCache, seed: int,
               progress: bool = True) -> PredictorData | None:
    """Predictor data (features, targets) of every usable node of a split's graphs, house by house via the run cache
    (missing houses built in sources.workers processes when the sources have a recipe); None if empty."""
    graphs = sources.graphs.get(split, {})
    if not graphs:
        return None
    ids = sorted(graphs)
    specs = _house_specs(sources, split, cfg, seed)
    missing = [sid for sid, spec in zip(ids, specs) if not runs.has(spec)]
    if sources.recipe is not None and sources.workers > 1 and len(missing) > 1:
        run_parallel([(_house_job, (sid, split, str(runs.root))) for sid in missing], sources.workers,
                     f"predictor data {split}", _init_worker, (sources.recipe,))
    parts = [_house_data(sources, split, sid, cfg, runs, seed) for sid in tqdm(ids, desc=f"predictor data {split}",
                                                                               disable=not progress, leave=False)]
    return concat_split(parts, specs, runs)


# ------------------------------------------------------------------------------------------------ training
def run_spec(kind: str, train_cfg: PredictorTrainConfig, seed: int, fit: PredictorData, calib: PredictorData | None) -> dict[str, Any]:
    """Full spec of one training run (the RunCache key)."""
    return train_spec(kind, train_cfg, seed, fit, calib)


def train_all(kinds: Sequence[str], seeds: Sequence[int], fit: PredictorData, calib: PredictorData | None,
              train_cfg: PredictorTrainConfig, runs: RunCache, progress: bool = True, workers: int = 1,
              data_paths: tuple[Path, Path | None] | None = None) -> tuple[dict[tuple[str, int], nn.Module], dict[tuple[str, int], dict[str, Any]]]:
    """Train (or load) each (kind, seed): {(kind, seed): best model (eval mode)}, {(kind, seed): training record}.

    With workers > 1 and data_paths (where fit / calib are stored), missing runs train in worker processes first."""
    keys = [(k, s) for s in seeds for k in kinds]
    specs = {key: run_spec(key[0], train_cfg, key[1], fit, calib) for key in keys}
    missing = [key for key in keys if not runs.has(specs[key])]
    if workers > 1 and data_paths is not None and len(missing) > 1:
        fit_path, calib_path = data_paths
        run_parallel([(train_job, (k, train_cfg, s, specs[(k, s)], str(runs.root), str(fit_path),
                                   str(calib_path) if calib_path else None)) for k, s in missing], workers, "predictor training")
    models, records = {}, {}
    for key in keys:
        kind, s = key
        records[key] = runs.get_or_run(specs[key], lambda d, k=kind, s=s: train_predictor(k, fit, calib, train_cfg, d, s, progress=progress))
        models[key], _, _ = load_model(runs.run_dir(specs[key]) / "best.pt")
    return models, records


def train_models(kinds: Sequence[str], fit: PredictorData, calib: PredictorData | None, train_cfg: PredictorTrainConfig,
                 runs: RunCache, seed: int, progress: bool = True) -> tuple[dict[str, nn.Module], dict[str, dict[str, Any]]]:
    """Train (or load) each kind with one seed: {kind: best model (eval mode)}, {kind: training record}."""
    models, records = train_all(kinds, [seed], fit, calib, train_cfg, runs, progress)
    return {k: m for (k, _), m in models.items()}, {k: r for (k, _), r in records.items()}


# ------------------------------------------------------------------------------------------------ evaluation
def calibrate(heatmaps: np.ndarray | None, data: PredictorData | None, cfg: Table3Config) -> tuple[NMSConfig, pd.DataFrame | None]:
    """NMS config with the calibrated threshold (or the configured one when calibration is off / impossible)."""
    if not cfg.calibrate_threshold or data is None or heatmaps is None:
        return cfg.nms, None
    best, table = select_threshold(heatmaps, data, cfg.nms, cfg.thresholds, cfg.threshold_metric)
    return replace(cfg.nms, threshold=best), table


def calibrate_model(model: nn.Module, calib: PredictorData | None, cfg: Table3Config
                    ) -> tuple[WaypointPredictor, np.ndarray | None, NMSConfig, pd.DataFrame | None]:
    """A model's predictor, its heatmaps on the calibration data (None without it) and its calibrated NMS + table."""
    pred = WaypointPredictor(model, cfg.nms)
    calib_hm = pred.heatmaps({"rgb": calib.rgb, "depth": calib.depth}) if calib is not None else None
    return (pred, calib_hm, *calibrate(calib_hm, calib, cfg))


def evaluate_models(models: Mapping[Any, nn.Module], datasets: Mapping[str, PredictorData | None], houses: Houses,
                    cfg: Table3Config) -> dict[str, Any]:
    """Calibrate each model (key: kind or (kind, seed)) on 'calib', evaluate on the EVAL_SPLITS: nms configs,
    heatmaps, per-node frames, summaries, keyed by (model key, split)."""
    out: dict[str, Any] = {"nms": {}, "calibration": {}, "heatmaps": {}, "per_node": {}, "summary": {}}
    for key, model in tqdm(models.items(), desc="evaluate predictors", leave=False):
        pred, calib_hm, nms_cfg, table = calibrate_model(model, datasets.get("calib"), cfg)
        out["nms"][key], out["calibration"][key] = nms_cfg, table
        for split in ["calib", *EVAL_SPLITS.values()]:
            data = datasets.get(split)
            if data is None:
                continue
            hm = calib_hm if split == "calib" else pred.heatmaps({"rgb": data.rgb, "depth": data.depth})
            unobstructed = {s: houses.navmesh(s).unobstructed for s in sorted(set(data.scene.tolist()))}
            df, summary = evaluate_heatmaps(hm, data, nms_cfg, unobstructed)
            out["heatmaps"][(key, split)], out["per_node"][(key, split)], out["summary"][(key, split)] = hm, df, summary
    return out


def train_eval_subset(fit: PredictorData, n: int, seed: int) -> PredictorData:
    """The fit nodes the "train" columns are measured on: all, or every node of seeded whole houses until >= n nodes
    (whole houses keep the number of houses to load for %Open small)."""
    if n <= 0 or n >= len(fit):
        return fit
    scenes = np.array(sorted(set(fit.scene.tolist())))
    order = np.random.default_rng([seed, zlib.crc32(b"table3-train-eval")]).permutation(len(scenes))
    counts = {sid: int(c) for sid, c in zip(*np.unique(fit.scene, return_counts=True))}
    chosen, total = set(), 0
    for i in order:
        if total >= n:
            break
        chosen.add(str(scenes[i]))
        total += counts[str(scenes[i])]
    return fit.subset(np.isin(fit.scene, sorted(chosen)))


def table3_frame(summaries: Mapping[tuple[Any, str], Mapping[str, float]], nms_cfgs: Mapping[Any, NMSConfig],
                 kinds: Sequence[str], seeds: Sequence[int] | None = None, counts: Mapping[str, int] | None = None) -> pd.DataFrame:
    """Our Table 3: the paper's columns (rows h, i, j), each followed by its std over seeds, then signed deltas,
    thresholds and counts. Summaries / nms are keyed by kind (one seed) or by (kind, seed) with `seeds` given."""
    keys = {k: ([(k, s) for s in seeds] if seeds is not None else [k]) for k in kinds}

    def values(kind: str, split: str, metric: str) -> np.ndarray:
        return np.array([float(summaries.get((key, split), {}).get(metric, math.nan)) for key in keys[kind]])

    rows = []
    for kind in kinds:
        row: dict[str, Any] = {"row": MODEL_ROWS[kind][0], "model": MODEL_ROWS[kind][1]}
        for prefix, split in EVAL_SPLITS.items():
            for m in METRICS:
                v = values(kind, split, m)
                row[f"{prefix}_{m}"] = float(np.mean(v))
                row[f"{prefix}_{m}{STD_SUFFIX}"] = float(np.std(v, ddof=1)) if len(v) > 1 else math.nan
        for prefix, split in EVAL_SPLITS.items():
            for m in ("signed_delta", "mean_pred", "mean_target"):
                row[f"{prefix}_{m}"] = float(np.mean(values(kind, split, m)))
            row[f"{prefix}_n_nodes"] = int(values(kind, split, "n_nodes")[0]) if len(keys[kind]) else 0
            row[f"{prefix}_n_empty_pred"] = float(np.mean(values(kind, split, "n_empty_pred")))
        thr = [float(nms_cfgs[key].min_score) for key in keys[kind]]
        row["nms_threshold"] = float(np.mean(thr))
        row["nms_thresholds"] = " ".join(f"{t:g}" for t in thr)
        row["seeds"] = len(keys[kind])
        for name, value in (counts or {}).items():
            row[name] = int(value)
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


def table3_claims(table: pd.DataFrame, cfg: Table3Config = Table3Config(),
                  per_node: Mapping[tuple[Any, str], pd.DataFrame] | None = None, seeds: Sequence[int] | None = None,
                  seed: int = 0) -> list[Claim]:
    """The paper's two Table 3 claims on val-unseen and on train (a claim that cannot be computed is NOT held).

    With per-node frames ({((kind, seed), split): frame}) and the seeds, each sub-claim is decided by a paired
    bootstrap over nodes pooled across seeds (held / not held / inconclusive, with ci95); else on the table's means."""
    checks: dict[str, Callable[[], Claim]] = {}
    for prefix, label in (("unseen", "val-unseen"), ("train", "train")):
        if per_node is not None and seeds is not None:
            split = EVAL_SPLITS[prefix]
            checks[f"{label}: U-Net closest but least open"] = lambda sp=split, p=prefix, lb=label: bootstrap_unet_claim(
                per_node, seeds, sp, p, lb, cfg, seed)
            checks[f"{label}: Transformer as open as baseline, closer"] = lambda sp=split, p=prefix, lb=label: bootstrap_transformer_claim(
                per_node, seeds, sp, p, lb, cfg, seed)
        else:
            checks[f"{label}: U-Net closest but least open"] = lambda p=prefix, lb=label: unet_claim(table, p, lb, cfg)
            checks[f"{label}: Transformer as open as baseline, closer"] = lambda p=prefix, lb=label: transformer_claim(table, p, lb, cfg)
    return evaluate(checks)


def node_ratios(per_node: Mapping[tuple[Any, str], pd.DataFrame], kind: str, seeds: Sequence[int], split: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per node, summed over seeds, the (numerator, denominator) of each Table 3 metric (pooled-over-seeds ratios).

    |Δ|: sum of |Δ| / seeds; Chamfer, Hausdorff: sum over seeds with a prediction / their count; %Open: 100 * open /
    predicted waypoints. Frames of all seeds must list the same nodes in the same order."""
    frames = [per_node[((kind, s), split)] for s in seeds]
    ref = frames[0][["scene", "node"]].to_numpy()
    for f in frames[1:]:
        if not np.array_equal(f[["scene", "node"]].to_numpy(), ref):
            raise ValueError(f"node_ratios: {kind} frames of {split} list different nodes across seeds")
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    out["abs_delta"] = (sum(f["abs_delta"].to_numpy(float) for f in frames), np.full(len(ref), float(len(frames))))
    for m in ("chamfer", "hausdorff"):
        vals = [f[m].to_numpy(float) for f in frames]
        out[m] = (sum(np.nan_to_num(v, nan=0.0) for v in vals), sum((~np.isnan(v)).astype(float) for v in vals))
    out["pct_open"] = (100.0 * sum(f["n_open"].to_numpy(float) for f in frames), sum(f["n_pred"].to_numpy(float) for f in frames))
    return out


def _boot(subs: Mapping[str, tuple[Callable[[np.ndarray], np.ndarray], str]], n_units: int, cfg: Table3Config, seed: int,
          label: str) -> list[Claim]:
    """Bootstrap claims {name: (margin statistic, detail)} on the same node resamples."""
    intervals = bootstrap_all({k: v[0] for k, v in subs.items()}, n_units, cfg.n_resamples, seed)
    return [bootstrap_claim(k, intervals[k], f"{subs[k][1]}; {n_units} nodes") for k in subs]


def _stat(r: tuple[np.ndarray, np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    """Ratio statistic of a (numerator, denominator) pair."""
    return ratio(*r)


def bootstrap_unet_claim(per_node: Mapping[tuple[Any, str], pd.DataFrame], seeds: Sequence[int], split: str, prefix: str,
                         label: str, cfg: Table3Config, seed: int) -> Claim:
    """'U-Net closest to the targets but least open', each part by paired bootstrap over nodes (seeds pooled)."""
    r = {k: {m: _stat(v) for m, v in node_ratios(per_node, k, seeds, split).items()} for k in ("baseline", "unet", "transformer")}
    point = {k: {m: float(f(np.arange(len(per_node[((k, seeds[0]), split)]))[None])[0]) for m, f in r[k].items()} for k in r}
    dtol = cfg.distance_tolerance_m
    closer = lambda m: lambda idx: np.minimum(r["baseline"][m](idx), r["transformer"][m](idx)) + dtol - r["unet"][m](idx)  # noqa: E731
    subs = {f"Chamfer U-Net <= min(others) + {dtol:g} [m]": (closer("chamfer"), _pts(point, "chamfer", "unet", ("baseline", "transformer"))),
            f"Hausdorff U-Net <= min(others) + {dtol:g} [m]": (closer("hausdorff"), _pts(point, "hausdorff", "unet", ("baseline", "transformer"))),
            "%Open U-Net < min(others) [pts]": (lambda idx: np.minimum(r["baseline"]["pct_open"](idx), r["transformer"]["pct_open"](idx))
                                                 - r["unet"]["pct_open"](idx), _pts(point, "pct_open", "unet", ("baseline", "transformer")))}
    n = len(per_node[(("unet", seeds[0]), split)])
    return all_of(f"{label}: U-Net is closest to the targets (lowest Chamfer and Hausdorff) but least open (lowest %Open)",
                  _boot(subs, n, cfg, seed, label), id=f"T3.unet.{prefix}")


def bootstrap_transformer_claim(per_node: Mapping[tuple[Any, str], pd.DataFrame], seeds: Sequence[int], split: str, prefix: str,
                                label: str, cfg: Table3Config, seed: int) -> Claim:
    """'Transformer as open as the baseline with lower or equal Chamfer and Hausdorff', by paired bootstrap over nodes."""
    r = {k: {m: _stat(v) for m, v in node_ratios(per_node, k, seeds, split).items()} for k in ("baseline", "transformer")}
    point = {k: {m: float(f(np.arange(len(per_node[((k, seeds[0]), split)]))[None])[0]) for m, f in r[k].items()} for k in r}
    tol, dtol = cfg.open_tolerance_pts, cfg.distance_tolerance_m
    subs = {f"%Open Transformer > baseline - {tol:g} [pts]": (lambda idx: r["transformer"]["pct_open"](idx) - r["baseline"]["pct_open"](idx) + tol,
                                                             _pts(point, "pct_open", "transformer", ("baseline",))),
            f"Chamfer Transformer <= baseline + {dtol:g} [m]": (lambda idx: r["baseline"]["chamfer"](idx) + dtol - r["transformer"]["chamfer"](idx),
                                                               _pts(point, "chamfer", "transformer", ("baseline",))),
            f"Hausdorff Transformer <= baseline + {dtol:g} [m]": (lambda idx: r["baseline"]["hausdorff"](idx) + dtol - r["transformer"]["hausdorff"](idx),
                                                                 _pts(point, "hausdorff", "transformer", ("baseline",)))}
    n = len(per_node[(("transformer", seeds[0]), split)])
    return all_of(f"{label}: Transformer as open as the baseline (%Open within {tol:g} pts or higher) "
                  f"with lower or equal Chamfer and Hausdorff", _boot(subs, n, cfg, seed, label), id=f"T3.transformer.{prefix}")


def _pts(point: Mapping[str, Mapping[str, float]], metric: str, kind: str, others: Sequence[str]) -> str:
    """'unet 0.612 vs baseline 0.640, transformer 0.633' (pooled point estimates)."""
    return f"{kind} {point[kind][metric]:.3f} vs " + ", ".join(f"{o} {point[o][metric]:.3f}" for o in others)


# ------------------------------------------------------------------------------------------------ result + entry points
@dataclass(eq=False)
class Table3Result:
    """Everything the notebook shows: our table, claims, data, heatmaps, per-node metrics, training records.

    models / records / nms / calibration / heatmaps / per_node are those of the first training seed (figures);
    seed_* hold every (kind, seed)."""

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
    seeds: list[int] = field(default_factory=list)
    seed_records: dict[tuple[str, int], dict[str, Any]] = field(default_factory=dict)
    seed_per_node: dict[tuple[tuple[str, int], str], pd.DataFrame] = field(default_factory=dict)

    def predictor(self, kind: str) -> WaypointPredictor:
        """A predictor of one kind with its calibrated NMS."""
        return WaypointPredictor(self.models[kind], self.nms[kind])

    def predicted_polar(self, kind: str, split: str, i: int) -> np.ndarray:
        """(P, 2) [angle, distance] of the waypoints predicted by `kind` at node i of `split`."""
        return peaks_polar(nms(self.heatmaps[(kind, split)][i], self.nms[kind]))

    def figures(self) -> dict[str, float]:
        """Headline numbers for figures.json (stable keys, e.g. 'unseen_chamfer_transformer'; means over seeds)."""
        out: dict[str, float] = {}
        for _, r in self.table.iterrows():
            for prefix in EVAL_SPLITS:
                for m in (*METRICS, "signed_delta"):
                    out[f"{prefix}_{m}_{r['kind']}"] = float(r[f"{prefix}_{m}"])
                for m in METRICS:
                    out[f"{prefix}_{m}_std_{r['kind']}"] = float(r[f"{prefix}_{m}{STD_SUFFIX}"])
            out[f"nms_threshold_{r['kind']}"] = float(r["nms_threshold"])
            out[f"best_epoch_{r['kind']}"] = float(self.records[r["kind"]].get("best_epoch") or 0)
        for split, data in self.datasets.items():
            out[f"n_nodes_{split}"] = float(len(data)) if data is not None else 0.0
        out["n_seeds"] = float(len(self.seeds))
        out.update({f"seconds_{k}": float(v) for k, v in self.timings.items()})
        return out


def run_table3(sources: Table3Sources, train_cfg: PredictorTrainConfig, cache_dir: str | Path, seed: int,
               cfg: Table3Config = Table3Config(), progress: bool = True, seeds: Sequence[int] | None = None) -> Table3Result:
    """The experiment on given sources: data per split, training of cfg.kinds with each of `seeds` (default [seed]),
    calibration, evaluation, table (mean and std over seeds), claims (paired bootstrap over nodes, seeds pooled)."""
    with torch_threads(cfg.num_threads):
        return _run_table3(sources, train_cfg, cache_dir, seed, cfg, progress, list(seeds) if seeds else [seed])


def _run_table3(sources: Table3Sources, train_cfg: PredictorTrainConfig, cache_dir: str | Path, seed: int,
                cfg: Table3Config, progress: bool, seeds: list[int]) -> Table3Result:
    """Body of run_table3 (see there)."""
    runs = RunCache(Path(cache_dir) / "runs")
    timings: dict[str, float] = {}
    datasets: dict[str, PredictorData | None] = {}
    specs = {}
    for split in ("fit", "calib", "val_unseen"):
        t = time.perf_counter()
        datasets[split] = split_data(sources, split, cfg, runs, seed, progress)
        specs[split] = _house_specs(sources, split, cfg, seed)
        timings[f"data_{split}"] = time.perf_counter() - t
    if datasets["fit"] is None:
        raise ValueError("run_table3: no training graphs (sources.graphs['fit'] is empty)")
    t = time.perf_counter()
    paths = (split_data_path(runs, specs["fit"]), split_data_path(runs, specs["calib"]) if datasets["calib"] is not None else None)
    models, records = train_all(cfg.kinds, seeds, datasets["fit"], datasets["calib"], train_cfg, runs, progress,
                                sources.workers if sources.recipe is not None else 1, paths)
    timings["train_call"] = time.perf_counter() - t
    timings.update({f"train_{k}_s{s}": float(r.get("train_seconds", 0.0)) for (k, s), r in records.items()})
    t = time.perf_counter()
    eval_sets = {**datasets, "fit": train_eval_subset(datasets["fit"], cfg.train_eval_nodes, seed)}
    ev = evaluate_models(models, eval_sets, sources.houses, cfg)
    timings["evaluate"] = time.perf_counter() - t
    counts = {"train_nodes": len(datasets["fit"]), "train_houses": len(sources.graphs.get("fit", {})),
              "unseen_houses": len(sources.graphs.get("val_unseen", {})),
              "unseen_nodes": len(datasets["val_unseen"]) if datasets["val_unseen"] is not None else 0,
              "train_eval_nodes": len(eval_sets["fit"])}
    table = table3_frame(ev["summary"], ev["nms"], cfg.kinds, seeds, counts)
    t = time.perf_counter()
    claims = table3_claims(table, cfg, ev["per_node"], seeds, seed)
    timings["claims"] = time.perf_counter() - t
    first = seeds[0]
    pick = lambda d: {k: v for (k, s), v in d.items() if s == first}  # noqa: E731
    pick2 = lambda d: {(k, sp): v for ((k, s), sp), v in d.items() if s == first}  # noqa: E731
    return Table3Result(table, claims, datasets, pick(models), pick(records), pick(ev["nms"]), pick(ev["calibration"]),
                        pick2(ev["heatmaps"]), pick2(ev["per_node"]), sources, cfg, timings, seeds, records, ev["per_node"])


def training_seeds(profile: Profile, seed: int) -> list[int]:
    """The predictor training seeds of a profile: seed, seed + 1, ... (predictor.seeds of them)."""
    return [seed + i for i in range(max(1, profile.predictor.seeds))]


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
    result = run_table3(sources, train_cfg, cache_dir, seed, cfg, progress, training_seeds(prof, seed))
    result.timings = {"sources": t_sources, **result.timings}
    export_agent_predictor(result, cache_dir / "predictor")
    return result


AGENT_PREDICTOR_KIND = "transformer"  # the paper's agents use its Transformer predictor


def export_agent_predictor(result: Table3Result, folder: str | Path) -> Path:
    """Export the Transformer of the first training seed with its calibrated NMS for the agents (predictor.api)."""
    kind = AGENT_PREDICTOR_KIND
    return _export(folder, result.models[kind], result.records[kind], result.nms[kind], result.seeds[0], len(result.datasets["fit"]))


def _export(folder: str | Path, model: nn.Module, record: Mapping[str, Any], nms_cfg: NMSConfig, seed: int, n_fit: int) -> Path:
    """Write the agents' predictor (model, its NMS, provenance) the same way whichever entry point trained it."""
    from vlnrepro.predictor.api import export_predictor

    model_cfg = PredictorModelConfig.from_dict(record["spec"]["cfg"]["model"])
    provenance = {"seed": seed, "best_epoch": record.get("best_epoch"), "train_spec_hash": record.get("spec_hash"),
                  "train_nodes": n_fit, "notebook": NOTEBOOK}
    return export_predictor(folder, model, AGENT_PREDICTOR_KIND, model_cfg, nms_cfg, provenance)


def agent_predictor(profile: Profile | str, output_dir: str | Path, seed: int, cfg: Table3Config = Table3Config(),
                    progress: bool = True) -> Path:
    """Only what the agents need of notebook 03, exported to <output_dir>/cache/predictor (see train_agent_predictor)."""
    prof = load_profile(profile) if isinstance(profile, str) else profile
    cache_dir = Path(output_dir) / "cache"
    with torch_threads(cfg.num_threads):
        sources = benchmark_sources(prof, cache_dir, seed, cfg)
    train_cfg = PredictorTrainConfig.from_profile(prof, sources.dims["rgb"], sources.dims["depth"])
    return train_agent_predictor(sources, train_cfg, cache_dir, seed, cache_dir / "predictor", cfg, progress)


def train_agent_predictor(sources: Table3Sources, train_cfg: PredictorTrainConfig, cache_dir: str | Path, seed: int,
                          folder: str | Path, cfg: Table3Config = Table3Config(), progress: bool = True) -> Path:
    """The fit + calibration data, the Transformer of training seed `seed` and its NMS calibration, exported to
    `folder`: the same run-cache entries as run_table3 (each reuses the other's), so the export equals the one
    table3() writes, without the other models, the other seeds and val-unseen."""
    runs = RunCache(Path(cache_dir) / "runs")
    with torch_threads(cfg.num_threads):
        fit = split_data(sources, "fit", cfg, runs, seed, progress)
        if fit is None:
            raise ValueError("train_agent_predictor: no training graphs (sources.graphs['fit'] is empty)")
        calib = split_data(sources, "calib", cfg, runs, seed, progress)
        models, records = train_all([AGENT_PREDICTOR_KIND], [seed], fit, calib, train_cfg, runs, progress)
        model, record = models[(AGENT_PREDICTOR_KIND, seed)], records[(AGENT_PREDICTOR_KIND, seed)]
        nms_cfg = calibrate_model(model, calib, cfg)[2]
    return _export(folder, model, record, nms_cfg, seed, len(fit))


def table_notes(result: Table3Result) -> str:
    """How our Table 3 was made (for the notebook / REPRODUCE.md)."""
    d = result.datasets
    n = {k: (len(v) if v is not None else 0) for k, v in d.items()}
    houses = {k: len(result.sources.graphs.get(k, {})) for k in d}
    thr = "; ".join(f"{MODEL_ROWS[r['kind']][1]} {r['nms_thresholds']}" for _, r in result.table.iterrows())
    how = ("calibrated per model and seed on the calibration houses (minimising |Δ|)"
           if result.config.calibrate_threshold and d["calib"] is not None else "fixed")
    rec = next(iter(result.records.values()), {})
    cfg = rec.get("spec", {}).get("cfg", {})
    n_eval = int(result.table["train_eval_nodes"].iloc[0]) if "train_eval_nodes" in result.table else n["fit"]
    return (f"Trained on {n['fit']} nodes of {houses['fit']} houses (train columns measured on {n_eval} of them); "
            f"val-unseen: {n['val_unseen']} nodes of {houses['val_unseen']} houses; {n['calib']} nodes of {houses['calib']} "
            f"held-out train houses select the epoch (val MSE) and the NMS threshold. Seeds {result.seeds}: every number is "
            f"the mean over seeds (std beside it); claims by paired bootstrap over nodes, seeds pooled, "
            f"{result.config.n_resamples} resamples. Training: {cfg.get('epochs')} epochs, batch {cfg.get('batch_size')}, "
            f"lr {cfg.get('lr')}, rotation augmentation {cfg.get('rotation_augment')}. NMS: clean variant, "
            f"<= {result.config.nms.max_peaks} peaks, +-{result.config.nms.angle_window * 3} deg window; score threshold {how}: "
            f"{thr}. %Open: straight path unobstructed for the R2R agent (NavMesh.unobstructed). Distances in metres, "
            f"horizontal plane, bin-centre predictions.")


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


def mean_std_view(table: pd.DataFrame) -> pd.DataFrame:
    """Our Table 3 for reading: each paper metric as 'mean ± std' over seeds, with the node / house / seed counts."""
    out = table[["row", "model"]].copy()
    for col in TABLE3_COLUMNS[2:]:
        std = table.get(col + STD_SUFFIX, pd.Series([math.nan] * len(table)))
        out[col] = [f"{m:.2f}" + ("" if not np.isfinite(s) else f" ± {s:.2f}") for m, s in zip(table[col], std)]
    for col in ("train_nodes", "unseen_houses", "seeds"):
        if col in table:
            out[col] = table[col]
    return out
