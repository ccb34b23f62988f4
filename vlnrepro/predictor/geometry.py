"""Heatmap geometry: (angle bin, distance bin) cells <-> relative polar coordinates <-> world positions.

Conventions (ARCHITECTURE.md): a relative angle is measured CLOCKWISE from the agent's heading, in
[0, 2pi); the world heading of that direction is ``heading - angle`` and its forward vector is
``(-sin, 0, -cos)``. Angle bin ``k`` (0..119) is centred on ``3 deg * k``; distance bin ``j`` (0..11)
is centred on ``(j + 1) * 0.25 m``. Panorama view ``i`` faces ``30 deg * i`` and its sector holds the
angle bins ``10 i - 5 .. 10 i + 4`` (mod 120), so view ``i`` of bin ``k`` is ``((k + 5) // 10) mod 12``.
"""

from __future__ import annotations

import math

import numpy as np

N_ANGLES = 120
N_DISTS = 12
N_VIEWS = 12
ANGLE_BIN = 2.0 * math.pi / N_ANGLES  # 3 degrees
DIST_BIN = 0.25  # metres
BINS_PER_VIEW = N_ANGLES // N_VIEWS  # 10
SECTOR_OFFSET = BINS_PER_VIEW // 2  # view i starts at bin 10 i - 5


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles (radians) into [0, 2pi)."""
    out = np.mod(angle, 2.0 * math.pi)
    out = np.where(out >= 2.0 * math.pi, 0.0, out)  # np.mod(-1e-18, 2pi) == 2pi
    return float(out) if np.ndim(out) == 0 else out


def cell_to_polar(k: np.ndarray | int, j: np.ndarray | int) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Centre of heatmap cell (k, j) as (relative clockwise angle in radians, distance in metres)."""
    angle = np.mod(np.asarray(k), N_ANGLES) * ANGLE_BIN
    dist = (np.asarray(j) + 1) * DIST_BIN
    if np.ndim(angle) == 0:
        return float(angle), float(dist)
    return angle, dist


def polar_to_cell(angle: np.ndarray | float, dist: np.ndarray | float) -> tuple[np.ndarray | int, np.ndarray | int]:
    """Cell of a relative (angle rad clockwise, distance m): k = round(angle/3deg) mod 120, j = round(d/0.25)-1 in 0..11."""
    k = np.mod(np.rint(np.asarray(angle, dtype=np.float64) / ANGLE_BIN).astype(np.int64), N_ANGLES)
    j = np.clip(np.rint(np.asarray(dist, dtype=np.float64) / DIST_BIN).astype(np.int64) - 1, 0, N_DISTS - 1)
    if k.ndim == 0:
        return int(k), int(j)
    return k, j


def view_of_bin(k: np.ndarray | int) -> np.ndarray | int:
    """Index of the panorama view whose 30-degree sector contains angle bin k."""
    v = np.mod((np.asarray(k) + SECTOR_OFFSET) // BINS_PER_VIEW, N_VIEWS)
    return int(v) if v.ndim == 0 else v


def view_of_angle(angle: np.ndarray | float) -> np.ndarray | int:
    """Index of the view containing a relative clockwise angle (radians)."""
    k, _ = polar_to_cell(angle, DIST_BIN)
    return view_of_bin(k)


def sector_bins(view: int) -> np.ndarray:
    """The 10 angle bins of view `view`'s sector, in increasing clockwise order (mod 120)."""
    return np.mod(np.arange(BINS_PER_VIEW) + BINS_PER_VIEW * view - SECTOR_OFFSET, N_ANGLES)


def world_to_polar(node_pos: np.ndarray, heading: float, points: np.ndarray) -> np.ndarray:
    """(K, 3) world points -> (K, 2) [relative clockwise angle in [0, 2pi), horizontal distance] from node_pos."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    d = pts - np.asarray(node_pos, dtype=np.float64)[None, :]
    dx, dz = d[:, 0], d[:, 2]
    dist = np.hypot(dx, dz)
    world_heading = np.arctan2(-dx, -dz)  # forward (-sin h, -cos h)
    angle = wrap_angle(heading - world_heading)
    return np.stack([np.atleast_1d(angle), dist], axis=1)


def polar_to_world(node_pos: np.ndarray, heading: float, angle: np.ndarray | float, dist: np.ndarray | float) -> np.ndarray:
    """Relative (angle clockwise, distance) -> world position(s) at the node's floor height; (3,) or (K, 3)."""
    a = np.asarray(angle, dtype=np.float64)
    d = np.asarray(dist, dtype=np.float64)
    h = heading - a
    p = np.asarray(node_pos, dtype=np.float64)
    out = np.stack([p[0] - d * np.sin(h), np.broadcast_to(p[1], h.shape), p[2] - d * np.cos(h)], axis=-1)
    return out


def polar_to_local_xy(polar: np.ndarray) -> np.ndarray:
    """(K, 2) [angle clockwise, distance] -> (K, 2) horizontal points in the agent frame (x right, y forward)."""
    p = np.asarray(polar, dtype=np.float64).reshape(-1, 2)
    return np.stack([p[:, 1] * np.sin(p[:, 0]), p[:, 1] * np.cos(p[:, 0])], axis=1)


def ray_world_headings(heading: float) -> np.ndarray:
    """World headings of the 120 rays through the angle-bin centres (bin k -> heading - 3deg*k)."""
    return heading - np.arange(N_ANGLES) * ANGLE_BIN
