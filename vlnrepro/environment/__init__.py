"""Environment: navigability + geodesics, motion (forward/turn, collision, sliding), RGB-D renderer, Env API."""

from vlnrepro.environment.agent import (
    MOVE_FORWARD, R2R_AGENT, RXR_AGENT, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, TurnBy, wrap_angle,
)
from vlnrepro.environment.env import AgentState, Env
from vlnrepro.environment.follower import FollowerConfig, ShortestPathFollower
from vlnrepro.environment.geodesic import DistanceField, Geodesic, GeodesicConfig, path_length
from vlnrepro.environment.motion import MotionModel, StepResult
from vlnrepro.environment.navmesh import NavMesh, NavMeshConfig
from vlnrepro.environment.rotation import direction_to_heading, heading_to_direction, heading_to_quaternion, quaternion_to_heading
from vlnrepro.environment.vector_env import VectorEnv

__all__ = [
    "MOVE_FORWARD", "R2R_AGENT", "RXR_AGENT", "STOP", "TURN_LEFT", "TURN_RIGHT", "AgentConfig", "TurnBy", "wrap_angle",
    "AgentState", "Env", "FollowerConfig", "ShortestPathFollower", "DistanceField", "Geodesic", "GeodesicConfig",
    "path_length", "MotionModel", "StepResult", "NavMesh", "NavMeshConfig", "direction_to_heading",
    "heading_to_direction", "heading_to_quaternion", "quaternion_to_heading", "VectorEnv", "Renderer", "RenderConfig",
]


def __getattr__(name: str):
    """Renderer / RenderConfig are imported on first use (the renderer module is heavier)."""
    if name in ("Renderer", "RenderConfig"):
        from vlnrepro.environment import renderer

        return getattr(renderer, name)
    raise AttributeError(f"module 'vlnrepro.environment' has no attribute {name!r}")
