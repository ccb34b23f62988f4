"""The embodied agent: cylinder dimensions, step sizes, and the low-level action vocabulary (VLN-CE ids)."""

from __future__ import annotations

import math
from dataclasses import dataclass

STOP = 0
MOVE_FORWARD = 1
TURN_LEFT = 2
TURN_RIGHT = 3
ACTION_NAMES = {STOP: "STOP", MOVE_FORWARD: "MOVE_FORWARD", TURN_LEFT: "TURN_LEFT", TURN_RIGHT: "TURN_RIGHT"}


@dataclass(frozen=True)
class AgentConfig:
    """A cylinder agent (metres, degrees).

    step_height: the tallest ledge the agent walks over; geometry below floor + step_height never blocks it.
      0.2 m is Habitat-sim's default navmesh `agent_max_climb`, which the VLN-CE navmeshes were built with.
    allow_sliding: a blocked forward step slides along the wall (R2R-CE) instead of staying put (RxR-CE).
    """

    height: float = 1.5
    radius: float = 0.10
    camera_height: float = 1.25
    step_height: float = 0.2
    forward_step: float = 0.25
    turn_angle_deg: float = 15.0
    allow_sliding: bool = True

    def __post_init__(self) -> None:
        if not (self.radius > 0 and self.height > self.step_height >= 0 and self.forward_step > 0 and self.turn_angle_deg > 0):
            raise ValueError(f"AgentConfig: inconsistent dimensions {self}")

    @property
    def turn_angle(self) -> float:
        """Turn angle in radians."""
        return math.radians(self.turn_angle_deg)


R2R_AGENT = AgentConfig(height=1.5, radius=0.10, camera_height=1.25, turn_angle_deg=15.0, allow_sliding=True)
RXR_AGENT = AgentConfig(height=0.88, radius=0.18, camera_height=0.88, turn_angle_deg=30.0, allow_sliding=False)


@dataclass(frozen=True)
class TurnBy:
    """A turn by an arbitrary yaw (radians, positive = LEFT / counter-clockwise, like heading).

    The paper's high-level actions turn by multiples of 3 degrees: use `TurnBy.clockwise_deg(3 * k)`.
    """

    yaw: float

    @staticmethod
    def clockwise(angle: float) -> "TurnBy":
        """Turn RIGHT by `angle` radians (the waypoint convention)."""
        return TurnBy(-float(angle))

    @staticmethod
    def clockwise_deg(angle_deg: float) -> "TurnBy":
        """Turn RIGHT by `angle_deg` degrees."""
        return TurnBy(-math.radians(angle_deg))


Action = int | TurnBy


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi
