"""Environment: navigability, geodesics, motion/collision, follower, Env and VectorEnv."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vlnrepro.environment import (
    MOVE_FORWARD, R2R_AGENT, RXR_AGENT, STOP, TURN_LEFT, TURN_RIGHT, Env, NavMesh, TurnBy, VectorEnv,
    heading_to_quaternion, path_length, quaternion_to_heading,
)
from vlnrepro.scenes.primitives import box_room

DATA = Path("../shared/data")
CLUTTER = [((1.0, 0, 1.0), (1.6, 0.9, 1.4)), ((2.5, 0, 2.2), (2.7, 2.5, 3.6)), ((0.6, 0, 3.0), (0.9, 0.5, 3.3)),
           ((3.0, 0, 0.5), (3.4, 0.15, 1.5))]  # the last one is below step height: walkable over


@functools.lru_cache(maxsize=None)
def _env(kind: str, agent: str = "r2r") -> Env:
    """Shared test envs (built once per module run)."""
    ag = R2R_AGENT if agent == "r2r" else RXR_AGENT
    scenes = {
        "empty": lambda: box_room(6.0, 4.0, 2.5, scene_id="empty"),
        "clutter": lambda: box_room(4.0, 4.0, 2.5, obstacles=CLUTTER, scene_id="clutter"),
        "wall": lambda: box_room(6.0, 4.0, 2.5, obstacles=[((2.9, 0, 0.0), (3.1, 2.5, 3.0))], scene_id="wall"),
        "closed": lambda: box_room(6.0, 4.0, 2.5, obstacles=[((3.0, 0, 1.0), (3.1, 2.5, 3.0)), ((4.9, 0, 1.0), (5.0, 2.5, 3.0)),
                                                             ((3.0, 0, 1.0), (5.0, 2.5, 1.1)), ((3.0, 0, 2.9), (5.0, 2.5, 3.0))],
                                   scene_id="closed"),
    }
    return Env(scenes[kind](), ag)


def _p(x: float, z: float) -> np.ndarray:
    return np.array([x, 0.0, z])


def _true_clearance(xz: np.ndarray, width: float, depth: float, boxes, step: float) -> float:
    """Analytic x-z distance from a point to the room walls and to every box taller than the step height."""
    x, z = xz
    d = min(x, width - x, z, depth - z)
    for lo, hi in boxes:
        if hi[1] <= step:
            continue
        dx = max(lo[0] - x, 0.0, x - hi[0])
        dz = max(lo[2] - z, 0.0, z - hi[2])
        d = min(d, math.hypot(dx, dz))
    return d


# ---------------------------------------------------------------- conventions
@given(st.floats(-math.pi, math.pi - 1e-9))
def test_quaternion_round_trip(h: float) -> None:
    assert abs(math.remainder(quaternion_to_heading(heading_to_quaternion(h)) - h, 2 * math.pi)) < 1e-9


def test_heading_zero_faces_minus_z_and_left_is_positive() -> None:
    env = _env("empty")
    env.teleport(_p(3.0, 2.0), 0.0)
    env.step(MOVE_FORWARD, render=False)
    assert np.allclose(env.state.position, [3.0, 0.0, 1.75])
    env.step(TURN_LEFT, render=False)
    assert math.isclose(env.state.heading, math.radians(15))
    env.step(TURN_RIGHT, render=False)
    env.step(TurnBy.clockwise_deg(90), render=False)  # now facing +x
    env.step(MOVE_FORWARD, render=False)
    assert np.allclose(env.state.position, [3.25, 0.0, 1.75])


# ---------------------------------------------------------------- navmesh
def test_navmesh_map_and_queries() -> None:
    nm = _env("clutter").navmesh
    assert nm.navigable.any() and nm.largest_island >= 0
    assert nm.is_navigable(_p(2.0, 0.5)) and not nm.is_navigable(_p(1.3, 1.2)) and not nm.is_navigable(_p(0.05, 2.0))
    assert nm.is_navigable(_p(3.2, 1.0))  # the low box is under the step height
    assert not nm.is_navigable(np.array([2.0, 1.5, 0.5]))  # floating above the floor
    rng = np.random.default_rng(0)
    pts = nm.sample_navigable(rng, 200)
    assert nm.is_navigable(pts).all() and {nm.island_of(p) for p in pts} == {nm.largest_island}
    s = nm.snap(_p(1.3, 1.2))
    assert nm.is_navigable(s) and np.hypot(s[0] - 1.3, s[2] - 1.2) < 0.5
    ij = nm.world_to_grid(_p(2.0, 0.5))
    assert np.allclose(nm.grid_to_world(ij)[[0, 2]], [2.0, 0.5], atol=nm.cell)
    assert nm.topdown_image().shape == nm.shape + (3,)


def test_ray_free_distances_match_walls() -> None:
    nm = _env("empty").navmesh
    p = _p(1.0, 2.0)
    headings = np.array([0.0, math.pi / 2, -math.pi / 2, math.pi])  # -z, -x, +x, +z
    free = nm.ray_free_distances(p, headings, max_dist=3.25, step=0.25)
    expected = np.floor(np.minimum([2.0 - 0.1, 1.0 - 0.1, 5.0 - 0.1, 2.0 - 0.1], 3.25) / 0.25) * 0.25
    assert np.allclose(free, expected)
    cont = nm.ray_free_distances(p, headings, step=0.0)
    assert np.all(np.abs(cont - np.minimum([1.9, 0.9, 4.9, 1.9], 3.25)) < 0.05)
    assert nm.free_distance(p, math.pi / 2, 3.25, 0.25) == free[1]


# ---------------------------------------------------------------- geodesic
def test_geodesic_close_to_euclidean_in_open_room() -> None:
    env = _env("empty")
    rng = np.random.default_rng(1)
    pts = env.navmesh.sample_navigable(rng, 12)
    for a, b in zip(pts[:6], pts[6:]):
        e = float(np.linalg.norm(a - b))
        g = env.geodesic(a, b)
        assert g >= e * 0.995 - 0.01
        assert g <= e * 1.015 + 0.03


def test_geodesic_around_obstacle_and_shortest_path() -> None:
    env = _env("wall")
    a, b = _p(1.5, 1.0), _p(4.5, 1.0)
    g = env.geodesic(a, b)
    assert g > 3.0 + 1.0  # must go around the wall's end at z = 3.0
    r = R2R_AGENT.radius + 0.02  # the clearance map is conservative by ~2 cm
    expected = 2 * math.hypot(2.9 - r - 1.5, 3.0 + r - 1.0) + 0.2 + 2 * r  # taut string around the wall's two corners
    assert abs(g - expected) / expected < 0.02
    path = env.shortest_path(a, b)
    assert np.allclose(path[0], a) and np.allclose(path[-1], b)
    assert all(env.navmesh.unobstructed(p, q) for p, q in zip(path[:-1], path[1:]))
    assert abs(path_length(path) - g) / g < 0.03
    assert not env.navmesh.unobstructed(a, b)


def test_unreachable_is_inf() -> None:
    env = _env("closed")
    inside, outside = _p(4.0, 2.0), _p(1.0, 2.0)
    assert env.navmesh.is_navigable(inside) and env.navmesh.is_navigable(outside)
    assert env.geodesic(outside, inside) == math.inf
    assert env.geodesic(inside, outside) == math.inf
    assert env.shortest_path(outside, inside).shape == (0, 3)
    assert env.geodesic(outside, _p(50.0, 50.0)) == math.inf  # off the map
    assert env.geodesic(outside, np.array([1.0, 5.0, 2.0])) == math.inf  # above the floor


# ---------------------------------------------------------------- motion
def test_forward_into_wall_slides_or_stays() -> None:
    start, heading = _p(2.0, 0.2), math.radians(-45)  # 0.2 m from the z=0 wall, heading toward -z and +x
    slide = _env("empty", "r2r")
    slide.teleport(start, heading)
    slide.step(MOVE_FORWARD, render=False)
    p = slide.state.position
    assert slide.previous_step_collided
    assert p[0] > start[0] + 0.1 and p[2] >= R2R_AGENT.radius - 1e-9 and p[2] < start[2]

    stay = _env("empty", "rxr")
    stay.teleport(_p(2.0, 0.25), heading)
    obs = stay.step(MOVE_FORWARD, render=False)
    assert obs["collided"] and np.allclose(stay.state.position, [2.0, 0.0, 0.25])
    stay.teleport(_p(2.0, 2.0), heading)
    assert not stay.step(MOVE_FORWARD, render=False)["collided"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["r2r", "rxr"]), st.integers(0, 2**31 - 1),
       st.lists(st.sampled_from([MOVE_FORWARD, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, "turn"]), min_size=10, max_size=80))
def test_agent_never_inside_geometry(agent: str, seed: int, actions: list) -> None:
    env = _env("clutter", agent)
    ag = env.agent
    rng = np.random.default_rng(seed)
    env.teleport(env.navmesh.sample_navigable(rng, 1)[0], float(rng.uniform(-math.pi, math.pi)))
    for a in actions:
        env.step(TurnBy.clockwise_deg(3 * int(rng.integers(0, 120))) if a == "turn" else a, render=False)
        p = env.state.position
        assert _true_clearance(p[[0, 2]], 4.0, 4.0, CLUTTER, ag.step_height) >= ag.radius - 1e-6
        assert env.navmesh.is_navigable(p)


def test_execute_waypoint_substeps() -> None:
    env = _env("empty")
    env.teleport(_p(1.0, 2.0), 0.0)
    out = env.execute_waypoint(math.pi / 2, 1.0)  # clockwise 90 deg: face +x, 4 sub-steps
    assert math.isclose(out["heading"], -math.pi / 2)
    pos = np.array(out["positions"])
    assert len(pos) == 4 and out["collisions"] == [False] * 4
    assert np.allclose(np.linalg.norm(np.diff(np.vstack([[1.0, 0, 2.0], pos]), axis=0), axis=1), 0.25)
    assert np.allclose(out["position"], [2.0, 0.0, 2.0])
    assert len(env.path_so_far) >= 5
    out = env.execute_waypoint(0.0, 0.6)
    assert len(out["positions"]) == 2


# ---------------------------------------------------------------- follower / env
@pytest.mark.parametrize("agent", ["r2r", "rxr"])
def test_follower_reaches_goal(agent: str) -> None:
    env = _env("wall", agent)
    start, goal = _p(1.5, 1.0), _p(4.5, 1.0)
    env.reset({"episode_id": 1, "start_position": start.tolist(), "start_rotation": heading_to_quaternion(0.0).tolist()}, render=False)
    actions, locations = env.follow(goal)
    assert actions[-1] == STOP and STOP not in actions[:-1]
    assert len(locations) == actions.count(MOVE_FORWARD) + 1 and np.allclose(locations[0], start)
    assert env.geodesic(locations[-1], goal) <= 0.5
    assert np.all(np.linalg.norm(np.diff(np.array(locations), axis=0), axis=1) <= 0.25 + 1e-9)
    for a in actions[:-1]:
        env.step(a, render=False)
    assert np.allclose(env.state.position, locations[-1])


def test_reset_validates_episode() -> None:
    from vlnrepro.io_utils import DataError

    with pytest.raises(DataError, match="start_rotation"):
        _env("empty").reset({"episode_id": 7, "start_position": [1, 0, 1]}, render=False)


def test_vector_env_matches_sequential() -> None:
    factory = functools.partial(box_room, 4.0, 4.0, 2.5, obstacles=CLUTTER, scene_id="clutter")
    episodes = [{"episode_id": k, "start_position": [0.5 + k, 0.0, 0.5], "start_rotation": heading_to_quaternion(-k).tolist()} for k in range(2)]
    acts = [[MOVE_FORWARD, TURN_LEFT], [TURN_RIGHT, MOVE_FORWARD], [MOVE_FORWARD, MOVE_FORWARD]]
    with VectorEnv([factory, factory], num_workers=2) as venv:
        venv.reset(episodes, render=False)
        par = [venv.step(a, render=False) for a in acts]
        wp = venv.execute_waypoint([0.5, 1.0], [0.75, 0.5])
    seq_envs = [Env(factory(), R2R_AGENT, seed=k) for k in range(2)]
    for e, ep in zip(seq_envs, episodes):
        e.reset(ep, render=False)
    for step_out, a in zip(par, acts):
        for k, e in enumerate(seq_envs):
            o = e.step(a[k], render=False)
            assert np.allclose(o["position"], step_out[k]["position"]) and o["collided"] == step_out[k]["collided"]
    for k, e in enumerate(seq_envs):
        w = e.execute_waypoint([0.5, 1.0][k], [0.75, 0.5][k])
        assert np.allclose(w["position"], wp[k]["position"]) and w["collisions"] == wp[k]["collisions"]


# ---------------------------------------------------------------- real meshes and generated houses
@pytest.mark.skipif(not (DATA / "habitat_test_assets").exists(), reason="../shared/data absent")
def test_habitat_test_scene_gets_a_map() -> None:
    import trimesh

    from vlnrepro.scenes.scene import Material, Scene

    mesh = trimesh.load(DATA / "habitat_test_assets/scenes/stage_floor1.glb", force="mesh")
    scene = Scene("stage_floor1", mesh, np.zeros(len(mesh.faces), np.int32), [Material("m", (0.5, 0.5, 0.5))])
    nm = NavMesh(scene, R2R_AGENT, cell=0.1)
    assert nm.navigable_area > 20.0
    rng = np.random.default_rng(0)
    a, b = nm.sample_navigable(rng, 2)
    env = Env(scene, R2R_AGENT, navmesh=nm)
    g = env.geodesic(a, b)
    assert math.isfinite(g) and g >= np.hypot(*(a - b)[[0, 2]]) * 0.99


def test_generated_house_rooms_reachable() -> None:
    from shapely import contains_xy
    from shapely.geometry import Polygon

    from vlnrepro.scenes import HouseConfig, generate_house

    scene = generate_house(0, HouseConfig(min_rooms=3, max_rooms=4))
    env = Env(scene, RXR_AGENT)
    nm = env.navmesh
    centres = nm.cell_centres()[nm.islands == nm.largest_island]
    for room in scene.metadata["rooms"]:
        assert contains_xy(Polygon(room["polygon"]), centres[:, 0], centres[:, 1]).sum() > 20, room
    rng = np.random.default_rng(0)
    a, b = nm.sample_navigable(rng, 2)
    env.teleport(a, 0.0)
    actions, locations = env.follow(b)
    assert env.geodesic(locations[-1], b) <= 0.5
    assert all(nm.is_navigable(p) for p in locations)


def test_tiny_island_without_zero_contour_does_not_crash(monkeypatch):
    """skfmm raises on islands with no zero contour (one-cell islands): fall back to straight-line distance."""
    import skfmm

    from vlnrepro.environment import Geodesic, NavMesh, R2R_AGENT
    from vlnrepro.scenes.primitives import box_room

    nm = NavMesh(box_room(2.0, 2.0), R2R_AGENT)
    geo = Geodesic(nm)

    def no_contour(*args, **kwargs):
        raise ValueError("the array phi contains no zero contour (no zero level set)")

    monkeypatch.setattr(skfmm, "distance", no_contour)
    a, b = np.array([0.5, 0.0, 0.5]), np.array([1.5, 0.0, 1.5])
    d = geo.distance(a, b)
    assert np.isfinite(d) and abs(d - np.hypot(1.0, 1.0)) < 0.1
