"""Benchmark: exact observations (render + encode) vs feature-lattice lookups at the same poses, and the NavMesh cache.

Encoder: the full profile's (64 px RGB-D views, EfficientNet-Lite0 ImageNet RGB + the default depth ResNet with
random weights: the same cost as the pretrained one). Exact = Renderer.render_panorama + PanoramaEncoder.encode
at the pose, no FeatureCache (every pose of a rollout is new). Lookup = FeatureLattice.lookup (nearest point on
the floor + nearest of 24 headings, float16 memmap gather -> float32) on a lattice built by that encoder.
Poses: seeded random navigable points on the lattice's island, uniform headings; the same poses for both, one
run, one process (torch: one thread; pinned to one core unless --no-pin).
  --quick (< 60 s): the lattice of a small box room (spacing 0.5 m).
  default: the lattice of one full-profile house (bench_train_000, spacing 0.25 m, main island), cached under
    --cache-dir (its build time is read back from meta.json), plus build seconds / MB per house and an estimate
    for the profile's houses from their lattice point counts (--estimate-houses N, 0 = skip).
NavMesh: a fresh NavMesh build of the full-profile house vs NavMeshCache.get of the stored one (median of runs).

Usage: python benchmarks/observations.py [--quick] [--no-pin] [--cache-dir DIR] [--estimate-houses N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from vlnrepro.config import load_profile
from vlnrepro.encoders import DepthEncoderConfig, PanoramaEncoder, RGBEncoder, make_depth_encoder
from vlnrepro.encoders.lattice import ExactObservations, LatticeConfig, LatticeSpec, LatticeStore, lattice_points, read_lattice_meta
from vlnrepro.environment import R2R_AGENT, NavMesh
from vlnrepro.environment.navmesh_cache import NavMeshCache
from vlnrepro.scenes import HouseConfig, benchmark_scene_ids, get_scene
from vlnrepro.scenes.primitives import box_room
from vlnrepro.scenes.scene import Scene

HOUSE = "bench_train_000"


def median_ms(fn, reps: int) -> float:
    """Median wall time of fn() in ms over reps calls."""
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def poses(navmesh: NavMesh, n: int, seed: int) -> list[tuple[np.ndarray, float]]:
    """n seeded random (navigable point of the main island, heading) pairs."""
    rng = np.random.default_rng(seed)
    pts = navmesh.sample_navigable(rng, n)
    return [(p, float(h)) for p, h in zip(pts, rng.uniform(-np.pi, np.pi, n))]


def bench_observations(scene: Scene, store: LatticeStore, n_poses: int, lookup_reps: int) -> dict[str, float]:
    """Median exact and lookup ms at the same poses, the lattice's size and build time."""
    lattice = store.get(scene)
    meta = read_lattice_meta(lattice.path)
    nm = store.navmesh(scene)
    exact = ExactObservations(lambda sid: scene, store.encoder, store.spec.render, store.spec.camera_height)
    sample = poses(nm, n_poses, seed=0)
    exact.features(scene.scene_id, *sample[0])  # warm-up (ray caches, allocator)
    lattice.lookup(*sample[0])
    t_exact = [median_ms(lambda p=p: exact.features(scene.scene_id, *p), 1) for p in sample]
    t_lookup = [median_ms(lambda p=p: lattice.lookup(*p), lookup_reps) for p in sample]
    dist = [lattice.lookup(*p).distance for p in sample]
    mb = sum(f.stat().st_size for f in lattice.path.iterdir()) / 2**20
    return {"exact_ms": statistics.median(t_exact), "lookup_ms": statistics.median(t_lookup), "points": lattice.n_points,
            "build_s": float(meta.get("build_seconds", float("nan"))), "mb": mb, "mean_dist": float(np.mean(dist)),
            "max_dist": float(np.max(dist))}


def bench_navmesh(scene: Scene, cell: float, cache_dir: Path, reps: int) -> dict[str, float]:
    """Median seconds of a fresh NavMesh build and of a NavMeshCache hit."""
    cache = NavMeshCache(cache_dir)
    cache.get(scene, R2R_AGENT, cell)  # store it
    fresh = [median_ms(lambda: NavMesh(scene, R2R_AGENT, cell), 1) for _ in range(reps)]
    hit = [median_ms(lambda: cache.get(scene, R2R_AGENT, cell), 1) for _ in range(reps)]
    return {"fresh_ms": statistics.median(fresh), "hit_ms": statistics.median(hit)}


def estimate_points(profile_name: str, n_houses: int, spacing: float, scene_cache: Path, nm_cache: Path) -> list[int]:
    """Lattice point counts of the first n_houses of the profile (train, val_unseen, test order)."""
    profile = load_profile(profile_name)
    ids = [sid for split in benchmark_scene_ids(profile.scenes).values() for sid in split][:n_houses]
    cache = NavMeshCache(nm_cache)
    counts = []
    for sid in ids:
        scene = get_scene(sid, scene_cache, HouseConfig.from_profile(profile.scenes))
        counts.append(len(lattice_points(cache.get(scene, R2R_AGENT, profile.env.navmesh_cell), spacing, "largest")))
    return counts


def main() -> None:
    """Print the measurements and the BENCH lines."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="box-room lattice, fewer poses (< 60 s)")
    ap.add_argument("--no-pin", action="store_true", help="do not pin the process to one CPU core")
    ap.add_argument("--cache-dir", default="cache/bench_observations", help="lattice / navmesh / scene cache (full mode)")
    ap.add_argument("--estimate-houses", type=int, default=41, help="full mode: houses whose lattice sizes give the estimate")
    args = ap.parse_args()
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    profile = load_profile("full")
    tmp = None
    if args.quick:
        tmp = tempfile.TemporaryDirectory(prefix="bench_obs_")
        root = Path(tmp.name)
    else:
        root = Path(args.cache_dir)
    house = get_scene(HOUSE, root / "scenes", HouseConfig.from_profile(profile.scenes))
    encoder = PanoramaEncoder(RGBEncoder(), make_depth_encoder(DepthEncoderConfig(), seed=0))
    if args.quick:
        scene = box_room(3.07, 2.61, obstacles=[((1.83, 0.0, 1.17), (3.07, 0.71, 2.61))], scene_id="bench_obs_box")
        spec = LatticeSpec.from_env(profile.env, R2R_AGENT, LatticeConfig(spacing=0.5))
        n_poses, lookup_reps, nav_reps = 6, 50, 3
    else:
        scene = house
        spec = LatticeSpec.from_env(profile.env, R2R_AGENT, LatticeConfig(spacing=0.25))
        n_poses, lookup_reps, nav_reps = 30, 200, 5
    store = LatticeStore(root / "lattices", encoder, spec, navmesh_cache_dir=root / "navmeshes", progress=not args.quick)
    obs = bench_observations(scene, store, n_poses, lookup_reps)
    nav = bench_navmesh(house, profile.env.navmesh_cell, root / "navmeshes_bench", nav_reps)
    print(f"scene {scene.scene_id}: {len(scene.mesh.faces)} faces, lattice {obs['points']} points x 24 headings "
          f"(spacing {spec.lattice.spacing} m), {obs['mb']:.1f} MB, built in {obs['build_s']:.1f} s")
    print(f"exact render+encode {obs['exact_ms']:.1f} ms | lookup {obs['lookup_ms'] * 1e3:.1f} us | "
          f"lookup distance to the lattice point: mean {obs['mean_dist']:.3f} m, max {obs['max_dist']:.3f} m")
    print(f"navmesh {HOUSE}: fresh build {nav['fresh_ms']:.0f} ms, cache hit {nav['hit_ms']:.1f} ms")
    if not args.quick and args.estimate_houses > 0:
        counts = estimate_points("full", args.estimate_houses, spec.lattice.spacing, root / "scenes", root / "navmeshes")
        per_point_s = obs["build_s"] / obs["points"]
        per_point_mb = obs["mb"] / obs["points"]
        total = sum(counts)
        print(f"{len(counts)} full-profile houses: {total} lattice points (per house {min(counts)}..{max(counts)}, "
              f"mean {total / len(counts):.0f}) -> estimated build {total * per_point_s / 3600:.2f} h on one core "
              f"at this run's {per_point_s * 1e3:.0f} ms/point, {total * per_point_mb / 1024:.2f} GB")
    print(f"(pinned to one core: {not args.no_pin}; load average {os.getloadavg()[0]:.1f}; {time.perf_counter() - t_start:.1f} s total)")
    print(f"BENCH obs_exact_ms={obs['exact_ms']:.2f} ms")
    print(f"BENCH obs_lookup_ms={obs['lookup_ms']:.4f} ms")
    print(f"BENCH obs_speedup={obs['exact_ms'] / obs['lookup_ms']:.0f} x")
    print(f"BENCH navmesh_cache_speedup={nav['fresh_ms'] / nav['hit_ms']:.1f} x")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
