"""Agents layer: action spaces, candidate building, execution (sliding, deadlock escape), oracles, augmentation."""

from __future__ import annotations

import functools
import math

import networkx as nx
import numpy as np
import pytest

from vlnrepro.agents import oracles
from vlnrepro.agents.action_spaces import (
    ACTION_SPACE_NAMES, HIGH_LEVEL_MAX_DECISIONS, LOWLEVEL_MAX_STEPS, action_space,
)
from vlnrepro.agents.augment import sample_in_sector
from vlnrepro.agents.candidates import build_candidates, make_candidates, nearest_node
from vlnrepro.agents.execution import execute, simulate
from vlnrepro.agents.oracles import Oracle, argmin_finite, oracle_action, resample_path
from vlnrepro.agents.random_policy import random_action
from vlnrepro.agents.rollout import blank_observation, run_episode
from vlnrepro.agents.types import DIRECTION_DIM, LOWLEVEL, SELECT, Observation, direction_encoding
from vlnrepro.environment import MOVE_FORWARD, R2R_AGENT, RXR_AGENT, STOP, TURN_LEFT, TURN_RIGHT, Env
from vlnrepro.scenes.primitives import box_room

D_RGB, D_DEPTH = 3, 2


@functools.lru_cache(maxsize=None)
def _room(agent: str = "r2r") -> Env:
    """An empty 6 x 4 m room (x in [0, 6], z in [0, 4])."""
    return Env(box_room(6.0, 4.0, 2.5, scene_id="agents_room"), R2R_AGENT if agent == "r2r" else RXR_AGENT)


@functools.lru_cache(maxsize=None)
def _closed() -> Env:
    """A room with a walled-off box x in [3, 5], z in [1, 3] (its inside is unreachable)."""
    walls = [((3.0, 0, 1.0), (3.1, 2.5, 3.0)), ((4.9, 0, 1.0), (5.0, 2.5, 3.0)), ((3.0, 0, 1.0), (5.0, 2.5, 1.1)),
             ((3.0, 0, 2.9), (5.0, 2.5, 3.0))]
    return Env(box_room(6.0, 4.0, 2.5, obstacles=walls, scene_id="agents_closed"), R2R_AGENT)


def _p(x: float, z: float) -> np.ndarray:
    return np.array([x, 0.0, z])


def _obs(env: Env) -> Observation:
    """Distinct per-view features (view i's row is all i) at the env's pose."""
    s = env.state
    rgb = np.repeat(np.arange(12, dtype=np.float32)[:, None], D_RGB, axis=1)
    depth = np.repeat(np.arange(12, dtype=np.float32)[:, None] + 100, D_DEPTH, axis=1)
    return Observation(rgb, depth, s.position, s.heading)


def _star() -> nx.Graph:
    """Node c at (3, 2) with neighbours ahead (-z), right (+x), behind (+z), left (-x) at 1 m (heading 0 faces -z)."""
    g = nx.Graph(scan="star")
    for n, (x, z) in {"c": (3, 2), "ahead": (3, 1), "right": (4, 2), "behind": (3, 3), "left": (2, 2)}.items():
        g.add_node(n, position=_p(x, z))
    for n in ("ahead", "right", "behind", "left"):
        g.add_edge("c", n, weight=1.0)
    return g


# ---------------------------------------------------------------- registry
def test_registry_parses_every_row_and_rejects_unknown_names():
    for name in ("graph", "graph-select", "graph-teleport", "lowlevel", "predictor", "predictor-aug", "mp3d-graph"):
        assert action_space(name).name == name
    f, fs = action_space("fixed:1"), action_space("fixed-select:0.25")
    assert (f.kind, f.forward_distance, f.n_forward_steps) == (LOWLEVEL, 1.0, 4)
    assert (fs.kind, fs.forward_distance, fs.n_forward_steps) == (SELECT, 0.25, 1)
    assert action_space("fixed-select:3.0").name == "fixed-select:3"
    assert action_space("graph").kind == SELECT and action_space("graph-teleport").kind == LOWLEVEL
    assert action_space("mp3d-graph").graph == "mp3d" and action_space("predictor-aug").augment
    with pytest.raises(ValueError, match="graph-select"):
        action_space("teleport")
    for bad in ("fixed:0.3", "fixed:0", "fixed-select:", "fixed:-1"):
        with pytest.raises(ValueError):
            action_space(bad)
    assert "fixed:D" in ACTION_SPACE_NAMES


def test_step_limits_do_not_cut_off_short_step_spaces():
    assert action_space("lowlevel").max_steps == LOWLEVEL_MAX_STEPS == 500
    assert action_space("fixed:2").max_steps == LOWLEVEL_MAX_STEPS
    assert action_space("graph").max_steps == action_space("predictor").max_steps == HIGH_LEVEL_MAX_DECISIONS == 20
    assert action_space("fixed-select:1").max_steps == 20
    assert action_space("graph-select").max_steps == action_space("fixed-select:0.25").max_steps == LOWLEVEL_MAX_STEPS


# ---------------------------------------------------------------- candidates
def test_graph_candidates_follow_the_direction_conventions():
    env, g = _room(), _star()
    env.teleport(_p(3, 2), 0.0)
    obs = _obs(env)
    c = build_candidates(action_space("graph"), obs, graph=g, node="c")
    by = {n: i for i, n in enumerate(c.payload)}
    expect = {"ahead": (0.0, 0), "right": (math.pi / 2, 3), "behind": (math.pi, 6), "left": (3 * math.pi / 2, 9)}
    for n, (angle, view) in expect.items():
        i = by[n]
        assert math.isclose(c.angle[i], angle, abs_tol=1e-9) and c.view[i] == view and math.isclose(c.distance[i], 1.0)
        assert np.allclose(c.features[i, :D_RGB], view) and np.allclose(c.features[i, D_RGB:D_RGB + D_DEPTH], view + 100)
        assert np.allclose(c.features[i, D_RGB + D_DEPTH:], direction_encoding(angle))
        assert np.allclose(c.positions[i], g.nodes[n]["position"])
    assert c.stop_index == c.k == 4 and not c.features[-1].any()
    assert c.features.shape == (5, D_RGB + D_DEPTH + DIRECTION_DIM)
    env.teleport(_p(3, 2), -math.pi / 2)  # facing +x: "right" is now straight ahead
    c = build_candidates(action_space("graph"), _obs(env), graph=g, node="c")
    assert c.view[c.payload.index("right")] == 0 and c.view[c.payload.index("ahead")] == 9


def test_graph_teleport_execution_records_the_teleport():
    env, g = _room(), _star()
    env.teleport(_p(3, 2), 0.0)
    space = action_space("graph")
    c = build_candidates(space, _obs(env), graph=g, node="c")
    n_before = len(env.path_so_far)
    res = execute(space, env, c, c.payload.index("right"))
    assert res.node == "right" and len(res.steps) == 1 and not res.stopped
    assert np.allclose(env.state.position, [4, 0, 2]) and math.isclose(env.state.heading, -math.pi / 2)
    assert len(env.path_so_far) == n_before + 1 and np.allclose(env.path_so_far[-1], res.positions[0])
    stop = execute(space, env, build_candidates(space, _obs(env), graph=g, node="right"), 1)
    assert stop.stopped and not stop.steps


def test_graph_select_directions_from_the_actual_position_and_one_step():
    env, g = _room(), _star()
    env.teleport(_p(3, 2.5), 0.0)  # half a metre behind node c
    space = action_space("graph-select")
    c = build_candidates(space, _obs(env), graph=g, navmesh=env.navmesh)
    assert c.payload[0] == "c" and math.isclose(c.angle[0], 0.0, abs_tol=1e-9)
    i = c.payload.index("right")
    assert math.isclose(c.angle[i], math.atan2(1.0, 0.5)) and np.allclose(c.distance, 0.25)
    assert np.all(np.isnan(c.positions))
    res = execute(space, env, c, i)
    assert len(res.steps) == 1
    moved = res.positions[0] - _p(3, 2.5)
    assert math.isclose(np.hypot(moved[0], moved[2]), 0.25, abs_tol=1e-6) and moved[0] > 0 and moved[2] < 0
    env.teleport(_p(3, 2.05), 0.0)  # within half a step of c: c itself is no candidate
    assert "c" not in build_candidates(space, _obs(env), graph=g, navmesh=env.navmesh).payload


def test_fixed_select_candidates_and_walk():
    env = _room()
    env.teleport(_p(1, 2), 0.0)
    space = action_space("fixed-select:1")
    c = build_candidates(space, _obs(env))
    assert c.k == 12 and list(c.view) == list(range(12)) and np.allclose(c.angle, np.arange(12) * math.pi / 6)
    assert np.allclose(c.distance, 1.0)
    res = execute(space, env, c, 3)  # view 3 = 90 deg right of -z = +x
    assert np.allclose(res.positions, [[1.25, 0, 2], [1.5, 0, 2], [1.75, 0, 2], [2.0, 0, 2]])
    assert res.collisions == [False] * 4 and res.escapes == 0 and math.isclose(env.state.heading, -math.pi / 2)
    assert math.isclose(res.travelled(_p(1, 2)), 1.0)


def test_predictor_candidates_from_a_heatmap():
    env = _room()
    env.teleport(_p(2, 2), 0.0)
    hm = np.zeros((120, 12), np.float32)
    hm[30, 3] = 9.0  # 90 deg clockwise, 1.0 m
    hm[115, 0] = 8.0  # 345 deg, 0.25 m: still view 0
    space = action_space("predictor")
    c = build_candidates(space, _obs(env), heatmap=hm)
    assert c.k == 2 and list(c.view) == [3, 0]
    assert np.allclose(c.angle, [math.pi / 2, math.radians(345)]) and np.allclose(c.distance, [1.0, 0.25])
    res = execute(space, env, c, 0)
    assert len(res.steps) == 4 and np.allclose(env.state.position, [3, 0, 2], atol=1e-6)
    with pytest.raises(ValueError, match="rng"):
        build_candidates(action_space("predictor-aug"), _obs(env), heatmap=hm, training=True)
    plain = build_candidates(action_space("predictor-aug"), _obs(env), heatmap=hm)  # evaluation = predictor
    assert np.allclose(plain.angle, c.angle)


def _fixed_predictor(hm: np.ndarray):
    """A real WaypointPredictor whose network outputs `hm` whatever the features."""
    import torch
    from torch import nn

    from vlnrepro.predictor.api import WaypointPredictor

    class Fixed(nn.Module):
        def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
            return torch.as_tensor(hm)[None].expand(rgb.shape[0], -1, -1)

    return WaypointPredictor(Fixed())


def test_predictor_candidates_from_a_waypoint_predictor_and_an_oracle_episode():
    env = _room()
    env.teleport(_p(1, 2), 0.0)
    hm = np.zeros((120, 12), np.float32)
    for k in (0, 30, 60, 90):  # ahead, right, behind, left at 1.5 m (bin 5)
        hm[k, 5] = 9.0
    pred = _fixed_predictor(hm)
    space = action_space("predictor")
    c = build_candidates(space, _obs(env), predictor=pred)
    assert c.k == 4 and sorted(c.view) == [0, 3, 6, 9] and np.allclose(c.distance, 1.5)
    aug = build_candidates(action_space("predictor-aug"), _obs(env), predictor=pred, training=True, rng=np.random.default_rng(0))
    assert sorted(aug.view) == sorted(c.view)
    orc = Oracle(space, env, _p(5, 2))
    res = run_episode(space, env, lambda o, cands, n: orc.act(cands, n), predictor=pred)
    assert res.stopped and env.geodesic(env.state.position, _p(5, 2)) < oracles.ORACLE_STOP_RADIUS
    assert res.decisions <= 4 and len(res.trajectory) == 1 + 6 * (res.decisions - 1)  # 6 sub-steps of 0.25 m each


def test_augmentation_stays_inside_the_sector():
    from vlnrepro.predictor.geometry import sector_bins

    rng = np.random.default_rng(0)
    hm = rng.uniform(-1, 10, size=(120, 12)).astype(np.float32)
    for view in range(12):
        cells = [sample_in_sector(hm, view, np.random.default_rng(view * 100 + s)) for s in range(40)]
        assert all(k in set(sector_bins(view)) for k, _ in cells)
        assert len({c for c in cells}) > 5  # it does re-sample
    assert sample_in_sector(np.zeros((120, 12)), 0, np.random.default_rng(1))[0] in set(sector_bins(0))  # flat: uniform
    env = _room()
    env.teleport(_p(2, 2), 0.3)
    peaks = np.zeros((120, 12), np.float32)
    peaks[[0, 30, 61, 95], [2, 5, 8, 11]] = 9.0
    hm2 = peaks + rng.uniform(0, 2, size=(120, 12)).astype(np.float32)
    space = action_space("predictor-aug")
    base = build_candidates(space, _obs(env), heatmap=hm2)
    for seed in range(20):
        aug = build_candidates(space, _obs(env), heatmap=hm2, training=True, rng=np.random.default_rng(seed))
        assert list(aug.view) == list(base.view)
        assert np.array_equal(aug.features[:, : D_RGB + D_DEPTH], base.features[:, : D_RGB + D_DEPTH])
    again = [build_candidates(space, _obs(env), heatmap=hm2, training=True, rng=np.random.default_rng(7)).angle for _ in range(2)]
    assert np.array_equal(*again)


# ---------------------------------------------------------------- low-level execution
def test_lowlevel_fixed_and_graph_teleport_actions():
    env = _room("rxr")
    env.teleport(_p(3, 2), 0.0)
    low = action_space("lowlevel")
    execute(low, env, None, TURN_LEFT)
    assert math.isclose(env.state.heading, math.radians(30))  # RxR agent: 30 deg
    execute(low, env, None, TURN_RIGHT)
    res = execute(low, env, None, MOVE_FORWARD)
    assert np.allclose(res.positions, [[3, 0, 1.75]]) and execute(low, env, None, STOP).stopped
    res = execute(action_space("fixed:1"), env, None, MOVE_FORWARD)
    assert len(res.steps) == 4 and np.allclose(env.state.position, [3, 0, 0.75])

    g, gt = _star(), action_space("graph-teleport")
    env.teleport(_p(3, 2), math.radians(-10))  # 10 deg right of -z: "ahead" is aligned (within 15)
    res = execute(gt, env, None, MOVE_FORWARD, graph=g, node="c")
    assert res.node == "ahead" and np.allclose(env.state.position, [3, 0, 1]) and math.isclose(env.state.heading, math.radians(-10))
    execute(gt, env, None, TURN_LEFT, graph=g, node="ahead")
    assert math.isclose(env.state.heading, math.radians(5))  # graph-teleport turns 15 deg, also for RxR
    env.teleport(_p(3, 2), math.radians(-20))
    res = execute(gt, env, None, MOVE_FORWARD, graph=g, node="c")
    assert res.collided and not res.steps and res.node == "c" and np.allclose(env.state.position, [3, 0, 2])


def test_simulate_does_not_move_the_env_and_matches_execute():
    env = _room()
    env.teleport(_p(1, 1), 0.4)
    space = action_space("fixed-select:2")
    c = build_candidates(space, _obs(env))
    before = env.state
    sim = simulate(space, env, c, 7)
    assert np.allclose(env.state.position, before.position) and env.state.heading == before.heading
    res = execute(space, env, c, 7)
    assert np.allclose(sim.position, res.position) and sim.collisions == res.collisions
    assert np.allclose(env.path_so_far[-len(res.steps):], res.positions)


# ---------------------------------------------------------------- sliding and the deadlock escape
def test_sliding_agent_slides_along_the_wall_without_escapes():
    env = _room("r2r")
    env.teleport(_p(3, 0.5), math.radians(-30))  # 30 deg right of -z, towards the wall z = 0
    space = action_space("fixed-select:1")
    res = execute(space, env, build_candidates(space, _obs(env)), 0)
    assert any(res.collisions) and res.escapes == 0
    assert env.state.position[0] > 3.4 and env.state.position[2] < 0.15


def test_escape_fires_only_when_stuck():
    env = _room("rxr")
    space = action_space("fixed-select:1")
    env.teleport(_p(3, 2), 0.0)
    free = execute(space, env, build_candidates(space, _obs(env)), 0)
    assert free.escapes == 0 and not any(free.collisions)
    env.teleport(_p(3, 0.5), 0.0)  # facing the wall z = 0 from 0.5 m: the second step is stuck
    res = execute(space, env, build_candidates(space, _obs(env)), 0)
    assert res.escapes >= 1 and len(res.steps) == 4
    assert all(res.collisions[1:]) and env.state.position[2] >= RXR_AGENT.radius - 1e-6
    assert abs(env.state.heading) < 1e-9  # turned back to the walk's heading
    low = execute(action_space("lowlevel"), env, None, MOVE_FORWARD)  # a single low-level step never escapes
    assert low.escapes == 0 and low.collisions == [True]
    r2r = _room("r2r")
    r2r.teleport(_p(3, 0.5), 0.0)
    assert execute(space, r2r, build_candidates(space, _obs(r2r)), 0).escapes == 0  # sliding: no escape


# ---------------------------------------------------------------- oracles
def _detour_graph() -> nx.Graph:
    """s -> x -> goal is short in space but heavy; s -> y -> z -> goal is the Dijkstra path."""
    g = nx.Graph(scan="detour")
    for n, (x, z) in {"s": (1, 2), "x": (2, 2), "y": (1, 1), "z": (2, 1), "goal": (3, 2), "far": (5, 3.5), "far2": (5.5, 3.5)}.items():
        g.add_node(n, position=_p(x, z))
    g.add_edge("s", "x", weight=1.0)
    g.add_edge("x", "goal", weight=10.0)
    g.add_edges_from([("s", "y"), ("y", "z"), ("z", "goal")], weight=1.0)
    g.add_edge("far", "far2", weight=0.5)  # another component
    return g


def test_graph_oracle_follows_dijkstra_and_stops_at_the_goal():
    env, g, space = _room(), _detour_graph(), action_space("graph")
    env.teleport(_p(1, 2), 0.0)
    c = build_candidates(space, _obs(env), graph=g, node="s")
    orc = Oracle(space, env, g.nodes["goal"]["position"], graph=g)
    assert orc.goal_node == "goal" and c.payload[orc.act(c, "s")] == "y"
    path = []
    node = "s"
    for _ in range(5):
        c = build_candidates(space, _obs(env), graph=g, node=node)
        res = execute(space, env, c, orc.act(c, node))
        if res.stopped:
            break
        node = res.node
        path.append(node)
    assert path == ["y", "z", "goal"] and res.stopped
    unreachable = Oracle(space, env, g.nodes["far"]["position"], graph=g, goal_node="far")
    env.teleport(_p(1, 2), 0.0)
    c = build_candidates(space, _obs(env), graph=g, node="s")
    assert unreachable.act(c, "s") == c.stop_index  # every candidate inf: STOP


def test_graph_teleport_oracle_turns_then_teleports():
    env, g, space = _room(), _detour_graph(), action_space("graph-teleport")
    env.teleport(_p(1, 2), 0.0)  # facing -z: y (at -z) is aligned
    orc = Oracle(space, env, g.nodes["goal"]["position"], graph=g)
    node, actions = "s", []
    for _ in range(40):
        a = orc.act(None, node)
        actions.append(a)
        res = execute(space, env, None, a, graph=g, node=node)
        node = res.node
        if a == STOP:
            break
    assert actions[0] == MOVE_FORWARD and node == "goal" and actions[-1] == STOP
    assert actions.count(MOVE_FORWARD) == 3


def test_argmin_finite_and_inf_candidates():
    assert argmin_finite(np.array([np.inf, 3.0, 2.0, np.inf]), 4) == 2
    assert argmin_finite(np.array([np.inf, np.inf]), 2) == 2
    assert argmin_finite(np.array([]), 0) == 0


def test_continuous_oracle_never_picks_an_unreachable_candidate(monkeypatch):
    env, space = _room(), action_space("fixed-select:1")
    env.teleport(_p(1, 2), 0.0)
    c = build_candidates(space, _obs(env))
    orc = Oracle(space, env, _p(5, 2))
    assert c.view[orc.act(c)] == 3  # the goal is at +x: view 3
    real = oracles.goal_distances

    def fake(env_, points, goal):
        d = real(env_, points, goal)
        return np.where(np.arange(len(d)) == 3, np.inf, d) if len(d) == 12 else d

    monkeypatch.setattr(oracles, "goal_distances", fake)
    choice = orc.act(c)
    assert choice != 3 and c.view[choice] in (2, 4)


def test_continuous_oracle_stops_when_the_goal_is_unreachable_or_near():
    env, space = _closed(), action_space("fixed-select:1")
    env.teleport(_p(1, 2), 0.0)
    c = build_candidates(space, _obs(env))
    assert math.isinf(env.geodesic(env.state.position, _p(4, 2)))
    assert oracle_action(space, env, c, _p(4, 2)) == c.stop_index  # inside the walled box: all inf -> STOP
    assert oracle_action(space, env, c, _p(1.5, 2.5)) == c.stop_index  # within 1.5 m
    assert oracle_action(action_space("lowlevel"), env, None, _p(4, 2)) == STOP


def test_rxr_oracle_follows_the_reference_path():
    env = Env(box_room(10.0, 4.0, 2.5, scene_id="agents_long"), RXR_AGENT)
    ref = np.array([[0.8, 0, 3.2], [9.2, 0, 3.2], [9.2, 0, 0.8], [0.8, 0, 0.8]])  # a U ending 2.4 m from its start
    env.teleport(ref[0], -math.pi / 2)
    space = action_space("fixed-select:1")
    orc = Oracle(space, env, ref[-1], reference_path=ref, dataset="rxr")
    res = run_episode(space, env, lambda o, c, n: orc.act(c, n))
    pts = res.positions
    assert res.stopped and env.geodesic(env.state.position, ref[-1]) < oracles.ORACLE_STOP_RADIUS
    assert pts[:, 0].max() > 7.0  # went round the U (cutting its corners by the 3 m ring), not straight to the goal
    r2r = Oracle(space, env, ref[-1])
    env.teleport(ref[0], -math.pi / 2)
    assert run_episode(space, env, lambda o, c, n: r2r.act(c, n)).positions[:, 0].max() < 2.0  # R2R's rule would not
    assert orc.progress == len(resample_path(ref)) - 1
    with pytest.raises(ValueError, match="reference path"):
        Oracle(space, env, ref[-1], dataset="rxr")


# ---------------------------------------------------------------- random policy
def test_random_action_is_uniform_and_seeded():
    env = _room()
    env.teleport(_p(2, 2), 0.0)
    c = build_candidates(action_space("fixed-select:1"), _obs(env))
    draws = [random_action(action_space("fixed-select:1"), c, np.random.default_rng(s)) for s in range(300)]
    assert set(draws) == set(range(13))
    low = [random_action(action_space("lowlevel"), None, np.random.default_rng(s)) for s in range(50)]
    assert set(low) == {0, 1, 2, 3}
    assert random_action(action_space("lowlevel"), None, np.random.default_rng(3)) == random_action(
        action_space("lowlevel"), None, np.random.default_rng(3))


def test_make_candidates_with_no_waypoint_has_only_stop():
    env = _room()
    env.teleport(_p(2, 2), 0.0)
    c = make_candidates(_obs(env), np.zeros(0), np.zeros(0))
    assert c.k == 0 and c.features.shape == (1, D_RGB + D_DEPTH + DIRECTION_DIM) and not c.features.any()
    with pytest.raises(ValueError, match="low-level"):
        build_candidates(action_space("lowlevel"), _obs(env))
    with pytest.raises(ValueError, match="graph"):
        build_candidates(action_space("graph"), _obs(env))


# ---------------------------------------------------------------- oracle episodes in a small house
@pytest.fixture(scope="module")
def house():
    """A generated 3-room house, its constructed graph and a far-apart start / goal node pair."""
    from vlnrepro.graphs.construction import construct_habitat_graph
    from vlnrepro.graphs.synthesis import RawGraphConfig, synthesize_raw_graph
    from vlnrepro.scenes import HouseConfig, generate_house

    scene = generate_house(7, HouseConfig(min_rooms=3, max_rooms=3))
    env = Env(scene, R2R_AGENT)
    raw = synthesize_raw_graph(scene, RawGraphConfig(), seed=0)
    graph, _ = construct_habitat_graph(raw, env.navmesh, geodesic=env.geo)
    start = sorted(graph.nodes)[0]
    dist = nx.single_source_dijkstra_path_length(graph, start, weight="weight")
    goal = max(dist, key=dist.get)
    return env, graph, start, goal


@pytest.mark.parametrize("name", ["graph", "graph-select", "lowlevel", "fixed-select:1", "graph-teleport", "fixed:1"])
def test_oracle_episode_reaches_the_goal(house, name):
    env, graph, start, goal = house
    space = action_space(name)
    s, g = graph.nodes[start]["position"], graph.nodes[goal]["position"]
    assert env.geodesic(s, g) > 5.0
    env.teleport(s, 0.3)
    orc = Oracle(space, env, g, graph=graph if space.needs_graph else None)
    res = run_episode(space, env, lambda o, c, n: orc.act(c, n), graph=graph if space.needs_graph else None, node=start)
    assert res.stopped and res.trajectory[-1]["stop"] and env.geodesic(env.state.position, g) < 3.0
    assert res.decisions < space.max_steps
    assert np.allclose(res.positions[0], s) and np.allclose(res.positions[-1], env.state.position)
    assert nearest_node(graph, s, env.navmesh) == start
