"""Predictor datasets: per graph node, panorama features + target heatmap + obstacle map + neighbours (npz)."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Hashable, Mapping

import numpy as np
from tqdm.auto import tqdm

from vlnrepro.io_utils import DataError, atomic_save_npz
from vlnrepro.predictor.geometry import BINS_PER_VIEW, N_ANGLES, N_DISTS, N_VIEWS
from vlnrepro.predictor.targets import RayFreeFn, TargetConfig, node_targets

FeatureFn = Callable[[str, np.ndarray, float], Mapping[str, np.ndarray]]
"""(scene_id, position (3,), heading) -> {'rgb': (12, Drgb), 'depth': (12, Ddepth)}."""

DATA_BEHAVIOUR = 1  # predictor data: nodes, targets (predictor.targets), navmesh rays: bump when the data change
FIELDS = ("rgb", "depth", "heatmap", "obstacle", "neighbours", "position", "heading", "scene", "node")


@dataclass(frozen=True, eq=False)
class PredictorData:
    """N nodes; neighbours is (N, Kmax, 2) [angle rad clockwise, distance m] padded with NaN."""

    rgb: np.ndarray  # (N, 12, Drgb) float32
    depth: np.ndarray  # (N, 12, Ddepth) float32
    heatmap: np.ndarray  # (N, 120, 12) float32
    obstacle: np.ndarray  # (N, 120, 12) bool
    neighbours: np.ndarray  # (N, Kmax, 2) float64, NaN padding
    position: np.ndarray  # (N, 3) float64
    heading: np.ndarray  # (N,) float64
    scene: np.ndarray  # (N,) str
    node: np.ndarray  # (N,) str

    def __post_init__(self) -> None:
        """Check shapes (errors name the field)."""
        validate(self, "<PredictorData>")

    def __len__(self) -> int:
        """Number of nodes."""
        return len(self.heatmap)

    def neighbour_polar(self, i: int) -> np.ndarray:
        """(K, 2) target waypoints of node i (padding removed)."""
        nb = self.neighbours[i]
        return nb[~np.isnan(nb[:, 0])]

    @property
    def n_targets(self) -> np.ndarray:
        """(N,) number of target waypoints per node."""
        return (~np.isnan(self.neighbours[:, :, 0])).sum(axis=1) if self.neighbours.size else np.zeros(len(self), int)

    def subset(self, index: np.ndarray) -> "PredictorData":
        """Rows `index` (int array or bool mask)."""
        return PredictorData(**{f: getattr(self, f)[index] for f in FIELDS})

    def fingerprint(self) -> str:
        """Short content hash (targets, features, node ids) used to tie checkpoints to their data."""
        h = hashlib.sha1()
        for f in ("heatmap", "rgb", "depth"):
            arr = np.ascontiguousarray(getattr(self, f))
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
        h.update("|".join(map(str, self.node)).encode())
        return h.hexdigest()[:16]

    def save(self, path: str | os.PathLike) -> Path:
        """Atomically write a compressed npz."""
        return atomic_save_npz(path, **{f: getattr(self, f) for f in FIELDS})

    @classmethod
    def load(cls, path: str | os.PathLike) -> "PredictorData":
        """Read an npz written by save, validating every field."""
        with np.load(path, allow_pickle=False) as z:
            missing = [f for f in FIELDS if f not in z.files]
            if missing:
                raise DataError(path, missing[0], "missing in predictor data file")
            arrays = {f: z[f] for f in FIELDS}
        obj = object.__new__(cls)
        for f in FIELDS:
            object.__setattr__(obj, f, arrays[f])
        validate(obj, str(path))
        return obj


def validate(d: PredictorData, source: str) -> None:
    """Raise DataError(source, field, problem) if a field has the wrong shape or dtype."""
    n = len(d.heatmap)
    expect = {
        "rgb": (3, (n, N_VIEWS)),
        "depth": (3, (n, N_VIEWS)),
        "heatmap": (3, (n, N_ANGLES, N_DISTS)),
        "obstacle": (3, (n, N_ANGLES, N_DISTS)),
        "neighbours": (3, (n,)),
        "position": (2, (n, 3)),
        "heading": (1, (n,)),
        "scene": (1, (n,)),
        "node": (1, (n,)),
    }
    for f, (ndim, prefix) in expect.items():
        arr = np.asarray(getattr(d, f))
        if arr.ndim != ndim or arr.shape[: len(prefix)] != prefix:
            raise DataError(source, f, f"expected {ndim}-d array starting with shape {prefix}, got {arr.shape}")
    if d.neighbours.shape[2] != 2:
        raise DataError(source, "neighbours", f"last axis must be 2 (angle, distance), got {d.neighbours.shape}")
    if d.obstacle.dtype != bool:
        raise DataError(source, "obstacle", f"expected bool, got {d.obstacle.dtype}")
    for f in ("rgb", "depth", "heatmap"):
        if not np.all(np.isfinite(getattr(d, f))):
            raise DataError(source, f, "contains non-finite values")


def pad_neighbours(polars: list[np.ndarray]) -> np.ndarray:
    """List of (K_i, 2) arrays -> (N, max K, 2) NaN-padded."""
    kmax = max([len(p) for p in polars], default=0)
    out = np.full((len(polars), kmax, 2), np.nan)
    for i, p in enumerate(polars):
        out[i, : len(p)] = p
    return out


def concat_data(parts: list[PredictorData]) -> PredictorData:
    """Concatenate datasets (neighbour padding re-aligned)."""
    if not parts:
        raise ValueError("concat_data: nothing to concatenate")
    nbrs = pad_neighbours([p.neighbour_polar(i) for p in parts for i in range(len(p))])
    arrays = {f: np.concatenate([getattr(p, f) for p in parts]) for f in FIELDS if f != "neighbours"}
    return PredictorData(neighbours=nbrs, **arrays)


def rotate_views(rgb: np.ndarray, depth: np.ndarray, heatmap: np.ndarray, r: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same node seen with the heading turned right by r * 30 deg: views roll by -r, angle bins by -10 r (last axes -2 / -2)."""
    return (
        np.roll(rgb, -r, axis=-2),
        np.roll(depth, -r, axis=-2),
        np.roll(heatmap, -BINS_PER_VIEW * r, axis=-2),
    )


def build_predictor_data(
    graphs: Mapping[str, Any],
    feature_fn: FeatureFn,
    ray_fns: Mapping[str, RayFreeFn],
    cfg: TargetConfig = TargetConfig(),
    seed: int = 0,
    random_heading: bool = True,
    max_nodes: int = 0,
    progress: bool = True,
) -> PredictorData:
    """Targets + features for every usable node of every graph (scene_id -> networkx graph).

    The reference heading of each node is uniform in [0, 2pi) from `seed` (or 0 if not random_heading);
    nodes without a neighbour in range are skipped; max_nodes > 0 keeps a seeded random subset.
    """
    rng = np.random.default_rng(seed)
    jobs: list[tuple[str, Hashable, float]] = []
    for scene in sorted(graphs):
        for node in sorted(graphs[scene].nodes, key=str):
            jobs.append((scene, node, float(rng.uniform(0, 2 * np.pi)) if random_heading else 0.0))
    rows: list[dict[str, Any]] = []
    for scene, node, heading in tqdm(jobs, desc="predictor targets", disable=not progress):
        if scene not in ray_fns:
            raise KeyError(f"build_predictor_data: no ray function for scene {scene!r}")
        t = node_targets(graphs[scene], node, heading, ray_fns[scene], cfg)
        if t is not None:
            rows.append({"scene": scene, "node": str(node), **t})
    if max_nodes and len(rows) > max_nodes:
        keep = np.sort(rng.choice(len(rows), size=max_nodes, replace=False))
        rows = [rows[i] for i in keep]
    if not rows:
        raise ValueError("build_predictor_data: no node has a neighbour in range")
    feats = [feature_fn(r["scene"], r["position"], r["heading"]) for r in tqdm(rows, desc="predictor features", disable=not progress)]
    return PredictorData(
        rgb=np.stack([np.asarray(f["rgb"], np.float32) for f in feats]),
        depth=np.stack([np.asarray(f["depth"], np.float32) for f in feats]),
        heatmap=np.stack([r["heatmap"] for r in rows]).astype(np.float32),
        obstacle=np.stack([r["obstacle"] for r in rows]),
        neighbours=pad_neighbours([r["neighbours"] for r in rows]),
        position=np.stack([r["position"] for r in rows]),
        heading=np.array([r["heading"] for r in rows]),
        scene=np.array([r["scene"] for r in rows]),
        node=np.array([r["node"] for r in rows]),
    )
