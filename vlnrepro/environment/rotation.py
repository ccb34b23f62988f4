"""Heading <-> quaternion ([x, y, z, w], yaw about +y) and heading <-> direction vectors."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def heading_to_quaternion(heading: float) -> np.ndarray:
    """Quaternion [x, y, z, w] of a yaw `heading` (radians) about +y."""
    return np.array([0.0, math.sin(heading / 2), 0.0, math.cos(heading / 2)])


def quaternion_to_heading(q: Sequence[float]) -> float:
    """Yaw (radians, [-pi, pi)) of quaternion [x, y, z, w]: the heading of its rotated forward (-z) vector."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0:
        raise ValueError("quaternion_to_heading: zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    # rotate forward (0, 0, -1): f = -(third column of the rotation matrix)
    fx = -(2 * (x * z + w * y))
    fz = -(1 - 2 * (x * x + y * y))
    return direction_to_heading(fx, fz)


def heading_to_direction(heading: float | np.ndarray) -> np.ndarray:
    """Unit forward vector(s) (x, z) of heading(s): (-sin h, -cos h); shape (..., 2)."""
    h = np.asarray(heading, dtype=np.float64)
    return np.stack([-np.sin(h), -np.cos(h)], axis=-1)


def direction_to_heading(dx: float | np.ndarray, dz: float | np.ndarray) -> float | np.ndarray:
    """Heading of a horizontal direction (dx, dz), in [-pi, pi)."""
    h = np.arctan2(-np.asarray(dx, float), -np.asarray(dz, float))
    h = (h + np.pi) % (2 * np.pi) - np.pi
    return float(h) if np.ndim(h) == 0 else h
