"""The shared vocabulary of the agents layer: observations, candidates, decisions (docs/experiments.md §1-3).

Everything an agent network sees at one decision is an `Observation` (the 12-view panorama features) and,
in select action spaces, a `Candidates` set built from it; what it outputs is logits over the candidates
(index K = STOP, always last) or over the 4 low-level actions (vlnrepro.environment.agent: STOP=0,
MOVE_FORWARD=1, TURN_LEFT=2, TURN_RIGHT=3). Conventions: ARCHITECTURE.md (angles clockwise from the heading).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

N_VIEWS = 12
DIRECTION_REPEAT = 32  # (cos, sin) of the candidate direction repeated 32 times (paper: 64-d direction encoding)
DIRECTION_DIM = 2 * DIRECTION_REPEAT
N_LOWLEVEL = 4  # STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
SELECT, LOWLEVEL = "select", "lowlevel"  # the two heads every agent network has


@dataclass(frozen=True)
class Observation:
    """Panorama features at one pose: rgb (12, Drgb), depth (12, Ddepth) float32; pose in Habitat coordinates."""

    rgb: np.ndarray
    depth: np.ndarray
    position: np.ndarray
    heading: float

    @property
    def views(self) -> np.ndarray:
        """(12, Drgb + Ddepth) per-view features."""
        return np.concatenate([self.rgb, self.depth], axis=1).astype(np.float32)


@dataclass(frozen=True)
class Candidates:
    """K candidate actions + STOP (index K).

    angle: (K,) relative clockwise radians in [0, 2pi); distance: (K,) metres the executor will try to move;
    view: (K,) index of the panorama view containing the direction; features: (K + 1, Dview + DIRECTION_DIM)
    float32, the view's features ++ direction encoding, STOP row all zeros; payload: per candidate what the
    executor needs (e.g. a graph node id); positions: (K, 3) where executing each candidate would end, when the
    builder knows it (graph nodes), else NaN.
    """

    angle: np.ndarray
    distance: np.ndarray
    view: np.ndarray
    features: np.ndarray
    payload: tuple[Any, ...] = ()
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def k(self) -> int:
        """Number of non-STOP candidates."""
        return len(self.angle)

    @property
    def stop_index(self) -> int:
        """Index of STOP (always last)."""
        return self.k


def direction_encoding(angle: np.ndarray | float) -> np.ndarray:
    """(..., 64) encoding of relative clockwise angles: (cos a, sin a) repeated 32 times."""
    a = np.asarray(angle, dtype=np.float64)
    pair = np.stack([np.cos(a), np.sin(a)], axis=-1)
    return np.tile(pair, DIRECTION_REPEAT).astype(np.float32)


def view_of_angle(angle: np.ndarray | float) -> np.ndarray:
    """Index of the panorama view whose 30-degree sector contains each relative clockwise angle (view i centred on 30i)."""
    a = np.mod(np.asarray(angle, dtype=np.float64), 2 * np.pi)
    return (np.floor((a + np.pi / N_VIEWS) / (2 * np.pi / N_VIEWS)).astype(int)) % N_VIEWS
