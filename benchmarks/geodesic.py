"""Benchmark the environment core: NavMesh build, geodesic field build, cached point query, forward step."""

from __future__ import annotations

import argparse
import time

import numpy as np

from vlnrepro.environment import MOVE_FORWARD, R2R_AGENT, TURN_LEFT, Env
from vlnrepro.scenes import HouseConfig, box_room, generate_house


def _bench(name: str, env: Env, n_fields: int, n_queries: int, n_steps: int, seed: int = 0) -> dict[str, float]:
    """Time field builds, cached queries and forward steps on one env."""
    rng = np.random.default_rng(seed)
    goals = env.navmesh.sample_navigable(rng, n_fields)
    t = time.perf_counter()
    for g in goals:
        env.geo.field(g)
    field_ms = (time.perf_counter() - t) / n_fields * 1e3
    starts = env.navmesh.sample_navigable(rng, n_queries)
    goal = goals[-1]
    env.geodesic(starts[0], goal)
    t = time.perf_counter()
    for s in starts:
        env.geodesic(s, goal)
    query_us = (time.perf_counter() - t) / n_queries * 1e6
    env.teleport(starts[0], 0.0)
    t = time.perf_counter()
    for k in range(n_steps):
        env.step(MOVE_FORWARD, render=False)
        if k % 4 == 3:
            env.step(TURN_LEFT, render=False)
    step_us = (time.perf_counter() - t) / n_steps * 1e6
    return {"scene": name, "grid": f"{env.navmesh.shape[0]}x{env.navmesh.shape[1]}", "field_ms": field_ms, "query_us": query_us, "step_us": step_us}


def main() -> None:
    """Print a table and the BENCH lines (house numbers when a house is benchmarked, else the box room)."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (< 45 s)")
    args = ap.parse_args()
    n_fields, n_queries, n_steps = (5, 2000, 1000) if args.quick else (20, 20000, 10000)
    rows = []
    t = time.perf_counter()
    env = Env(box_room(8.0, 6.0, 2.5, obstacles=[((3, 0, 0), (3.2, 2.5, 4)), ((5, 0, 2), (6, 0.8, 3))]), R2R_AGENT)
    box_build = time.perf_counter() - t
    rows.append(_bench("box_room 8x6", env, n_fields, n_queries, n_steps) | {"navmesh_s": box_build})
    t = time.perf_counter()
    house = generate_house(1, HouseConfig())
    env = Env(house, R2R_AGENT)
    rows.append(_bench(f"house seed 1 ({len(house.metadata['rooms'])} rooms)", env, n_fields, n_queries, n_steps) | {"navmesh_s": time.perf_counter() - t})
    print(f"{'scene':32s} {'grid':>9s} {'navmesh s':>10s} {'field ms':>9s} {'query us':>9s} {'step us':>8s}")
    for r in rows:
        print(f"{r['scene']:32s} {r['grid']:>9s} {r['navmesh_s']:10.2f} {r['field_ms']:9.2f} {r['query_us']:9.2f} {r['step_us']:8.1f}")
    h = rows[-1]
    print(f"BENCH geodesic_query_us={h['query_us']:.2f} us")
    print(f"BENCH forward_step_us={h['step_us']:.1f} us")
    print(f"BENCH geodesic_field_ms={h['field_ms']:.2f} ms")


if __name__ == "__main__":
    main()
