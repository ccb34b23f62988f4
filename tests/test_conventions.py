"""Cross-module contract: renderer views, motion, waypoint geometry and heatmap bins agree on directions
(ARCHITECTURE.md: heading 0 faces -z, positive yaw turns left, waypoint angles and views go clockwise)."""

import math

import numpy as np
import pytest

from vlnrepro.config import EnvConfig
from vlnrepro.environment import R2R_AGENT, Env
from vlnrepro.environment.renderer import Renderer, RenderConfig
from vlnrepro.predictor.geometry import polar_to_cell, polar_to_world, view_of_bin
from vlnrepro.scenes.primitives import box_room

CENTRE = np.array([4.0, 0.0, 4.0])
HALF = 0.3  # half size of the box


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, 2.0, -2.5])
def test_object_at_90_degrees_clockwise_is_in_view_3_bin_30_and_reached_by_the_waypoint(heading):
    box = polar_to_world(CENTRE, heading, math.pi / 2, 2.0)  # 2 m to the agent's right
    room = box_room(8.0, 8.0, obstacles=[((box[0] - HALF, 0.0, box[2] - HALF), (box[0] + HALF, 1.6, box[2] + HALF))])

    pano = Renderer(room, RenderConfig(rgb_res=16, depth_res=16)).render_panorama(CENTRE, heading, 1.25)
    centre_depth = pano["depth"][:, 8, 8]
    assert int(np.argmin(centre_depth)) == 3  # view 3 faces 90 deg clockwise
    assert 2.0 - HALF * math.sqrt(2) - 0.05 <= centre_depth[3] <= 2.0 - HALF + 0.05
    k, j = polar_to_cell(math.pi / 2, 2.0)
    assert (k, j) == (30, 7) and view_of_bin(k) == 3

    env = Env(room, R2R_AGENT, EnvConfig(rgb_res=16, depth_res=16))
    env.teleport(CENTRE, heading)
    out = env.execute_waypoint(math.pi / 2, 1.0)  # 1 m towards the box (stops short of it)
    expected = polar_to_world(CENTRE, heading, math.pi / 2, 1.0)
    assert np.allclose(out["position"][[0, 2]], expected[[0, 2]], atol=0.02)
    assert not any(out["collisions"])
    blocked = env.execute_waypoint(0.0, 1.0)  # straight on into the box: collides
    assert any(blocked["collisions"])
