"""Ground-truth 120 x 12 waypoint heatmaps (and obstacle maps) for the nodes of a connectivity graph.

A node's target is built from its graph neighbours whose horizontal distance is within
[min_dist, max_dist] (0.25-3.25 m): each marks cell (k, j) = polar_to_cell(angle, distance) and is
spread by a Gaussian whose peak is ``peak`` (10); overlapping Gaussians combine by max. Angle
distance wraps at 360 degrees; distance does not.

Smoothing variants:
- ``"code"`` (released code): sigma = 1 angle bin (3 deg) x 2 distance bins (0.5 m).
- ``"paper"`` (Sec. 4.3, "Gaussian distribution with variance of 1.75m and 15 deg"): we read the two
  numbers as standard deviations (they carry the units of a standard deviation, not of a variance):
  sigma = 15 deg = 5 angle bins x 1.75 m = 7 distance bins. (Note: 5 x 7 cells is also exactly the
  extent of a +-2 / +-3 bin window around the code's sigma 1 x 2 kernel, so the paper's numbers may
  describe the code's kernel size; that reading is the ``"code"`` variant.)

Obstacle map: 120 straight rays through the angle-bin centres, sampled in 0.25 m steps, give a free
distance per ray; cell (k, j) is an obstacle cell when its centre (j+1)*0.25 m lies beyond ray k's
free distance. "Obstacle first": target cells on obstacle cells are zeroed.

Node filtering: a node with no neighbour in range has no target (``node_targets`` returns None).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Hashable

import numpy as np

from vlnrepro.predictor.geometry import (
    DIST_BIN,
    N_ANGLES,
    N_DISTS,
    cell_to_polar,
    polar_to_cell,
    polar_to_world,
    ray_world_headings,
    world_to_polar,
)

__all__ = [
    "TargetConfig",
    "RayFreeFn",
    "gaussian_heatmap",
    "obstacle_map",
    "neighbour_polar",
    "node_targets",
    "navmesh_ray_fn",
    "cell_to_polar",
    "polar_to_cell",
    "polar_to_world",
]

RayFreeFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(position (3,), world_headings (120,)) -> free distance along each ray in metres (120,)."""

_EPS = 1e-6


@dataclass(frozen=True)
class TargetConfig:
    """How target heatmaps are built."""

    smoothing: str = "code"  # "code" | "paper"
    peak: float = 10.0
    min_dist: float = 0.25
    max_dist: float = 3.25
    obstacle_first: bool = True
    ray_step: float = DIST_BIN
    ray_max_dist: float = N_DISTS * DIST_BIN

    def __post_init__(self) -> None:
        """Validate the smoothing name and distances."""
        if self.smoothing not in ("code", "paper"):
            raise ValueError(f"TargetConfig.smoothing: expected 'code' or 'paper', got {self.smoothing!r}")
        if not 0 <= self.min_dist < self.max_dist:
            raise ValueError(f"TargetConfig: need 0 <= min_dist < max_dist, got {self.min_dist}, {self.max_dist}")

    @property
    def sigma_bins(self) -> tuple[float, float]:
        """Gaussian standard deviation in (angle bins, distance bins)."""
        return (1.0, 2.0) if self.smoothing == "code" else (5.0, 7.0)


def gaussian_heatmap(cells: np.ndarray, cfg: TargetConfig = TargetConfig()) -> np.ndarray:
    """(K, 2) integer cells (k, j) -> (120, 12) float32 heatmap: max over per-cell Gaussians of peak cfg.peak."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(cells) == 0:
        return np.zeros((N_ANGLES, N_DISTS), dtype=np.float32)
    sa, sd = cfg.sigma_bins
    k = np.arange(N_ANGLES)[None, :, None]
    j = np.arange(N_DISTS)[None, None, :]
    dk = np.abs(k - cells[:, 0, None, None])
    dk = np.minimum(dk, N_ANGLES - dk)  # wrap on angle
    dj = j - cells[:, 1, None, None]
    g = cfg.peak * np.exp(-0.5 * (dk / sa) ** 2 - 0.5 * (dj / sd) ** 2)
    return g.max(axis=0).astype(np.float32)


def obstacle_map(free_dist: np.ndarray) -> np.ndarray:
    """(120,) free distance per ray (m) -> (120, 12) bool, True where the cell centre lies beyond the first obstacle."""
    free = np.asarray(free_dist, dtype=np.float64)
    if free.shape != (N_ANGLES,):
        raise ValueError(f"obstacle_map: free_dist must have shape ({N_ANGLES},), got {free.shape}")
    centres = (np.arange(N_DISTS) + 1) * DIST_BIN
    return centres[None, :] > free[:, None] + _EPS


def neighbour_polar(
    node_pos: np.ndarray, heading: float, neighbour_positions: np.ndarray, cfg: TargetConfig = TargetConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Relative (angle, horizontal distance) of neighbours, keeping those in [min_dist, max_dist]; returns (polar (K,2), kept mask)."""
    if len(neighbour_positions) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=bool)
    polar = world_to_polar(node_pos, heading, neighbour_positions)
    keep = (polar[:, 1] >= cfg.min_dist - _EPS) & (polar[:, 1] <= cfg.max_dist + _EPS)
    return polar[keep], keep


def _node_position(graph: Any, node: Hashable) -> np.ndarray:
    """Node attribute 'position' as a (3,) float64 array, with a clear error when missing."""
    attrs = graph.nodes[node]
    if "position" not in attrs:
        raise KeyError(f"graph node {node!r}: missing attribute 'position'")
    pos = np.asarray(attrs["position"], dtype=np.float64)
    if pos.shape != (3,):
        raise ValueError(f"graph node {node!r}: attribute 'position' must have shape (3,), got {pos.shape}")
    return pos


def node_targets(
    graph: Any,
    node: Hashable,
    reference_heading: float,
    ray_free_fn: RayFreeFn,
    cfg: TargetConfig = TargetConfig(),
) -> dict[str, Any] | None:
    """Target of one node: heatmap (120,12) f32, obstacle (120,12) bool, neighbours (K,2) angle/dist; None if no neighbour in range."""
    pos = _node_position(graph, node)
    nbr_ids = list(graph.neighbors(node))
    nbr_pos = np.stack([_node_position(graph, n) for n in nbr_ids]) if nbr_ids else np.zeros((0, 3))
    polar, keep = neighbour_polar(pos, reference_heading, nbr_pos, cfg)
    if len(polar) == 0:
        return None
    free = np.asarray(ray_free_fn(pos, ray_world_headings(reference_heading)), dtype=np.float64)
    if free.shape != (N_ANGLES,):
        raise ValueError(f"ray_free_fn for node {node!r}: expected shape ({N_ANGLES},), got {free.shape}")
    k, j = polar_to_cell(polar[:, 0], polar[:, 1])
    heatmap = gaussian_heatmap(np.stack([k, j], axis=1), cfg)
    obstacle = obstacle_map(free)
    if cfg.obstacle_first:
        heatmap = np.where(obstacle, 0.0, heatmap).astype(np.float32)
    return {
        "heatmap": heatmap,
        "obstacle": obstacle,
        "neighbours": polar,
        "neighbour_ids": [n for n, kept in zip(nbr_ids, keep) if kept],
        "free_dist": free,
        "position": pos,
        "heading": float(reference_heading),
    }


def navmesh_ray_fn(navmesh: Any, cfg: TargetConfig = TargetConfig()) -> RayFreeFn:
    """Adapter: a NavMesh-like object with ray_free_distances(p, world_headings, max_dist, step) -> RayFreeFn."""

    def fn(position: np.ndarray, world_headings: np.ndarray) -> np.ndarray:
        return navmesh.ray_free_distances(position, world_headings, max_dist=cfg.ray_max_dist, step=cfg.ray_step)

    return fn
