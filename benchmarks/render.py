"""Benchmark: ms per 12-view panorama of the Embree renderer, and its ratio to a bare embreex cast.

Scenes: a generated ~7k-face apartment and a ~200k-face house (a generated house at high tessellation,
subdivided until it has >= 200k faces). Resolutions: 64 px, 128 px and paper (224 px RGB + 256 px depth).
Cameras: the centre of every room (R2R camera height 1.25 m), a few headings each.
The bare baseline casts exactly the same rays with the same embreex calls (one per resolution, depth-only
casts with the max-depth cut) on its own EmbreeScene, with no shading; runs are interleaved so that
load from other processes hits both alike. Pinned to one core unless --no-pin.

Usage: python benchmarks/render.py [--quick] [--no-pin]
"""

from __future__ import annotations

import argparse
import os
import time

import embreex.mesh_construction as embree_mesh
import embreex.rtcore_scene as embree_scene
import numpy as np

from vlnrepro.environment.renderer import Renderer, RenderConfig, camera_rays, yaw_matrix
from vlnrepro.scenes.house import HouseConfig, generate_house
from vlnrepro.scenes.scene import Scene

CAMERA_HEIGHT = 1.25
RESOLUTIONS = {"64": (64, 64), "128": (128, 128), "paper": (224, 256)}


def house_near(target_faces: int, seeds: range = range(20), max_detail: int = 5) -> Scene:
    """The generated house (over seeds and tessellation details) whose face count is nearest target_faces.

    Stops at the first house within 10 % of the target; if none is within 25 %, subdivides the best
    smaller house (every triangle split in 4) until it reaches the target.
    """
    best: tuple[float, int, int] | None = None
    for seed in seeds:
        for detail in range(1, max_detail + 1):
            faces = len(generate_house(seed, HouseConfig(detail=detail)).mesh.faces)
            err = abs(np.log(faces / target_faces))
            if best is None or err < best[0]:
                best = (err, seed, detail)
            if faces > 1.5 * target_faces or err < np.log(1.1):
                break
        if best is not None and best[0] < np.log(1.1):
            break
    assert best is not None
    _, seed, detail = best
    scene, sub = generate_house(seed, HouseConfig(detail=detail)), 0
    while len(scene.mesh.faces) < target_faces / 1.25:
        sub += 1
        scene = generate_house(seed, HouseConfig(detail=detail, subdivide=sub))
    return scene


def camera_poses(scene: Scene, per_room: int, seed: int) -> list[tuple[np.ndarray, float]]:
    """(floor position, heading) at the centre of every room with `per_room` random headings."""
    rng = np.random.default_rng(seed)
    poses = []
    for room in scene.metadata["rooms"]:
        c = np.mean(np.asarray(room["polygon"], float), axis=0)
        for h in rng.uniform(0, 2 * np.pi, per_room):
            poses.append((np.array([c[0], room["floor_y"], c[1]]), float(h)))
    return poses


class BareCaster:
    """The same rays as the renderer, cast with plain embreex calls and no shading."""

    def __init__(self, scene: Scene, cfg: RenderConfig):
        """Own EmbreeScene of the mesh; per-resolution heading-0 rays of all views."""
        self.cfg = cfg
        self.embree = embree_scene.EmbreeScene()
        embree_mesh.TriangleMesh(self.embree, np.asarray(scene.mesh.vertices, np.float32), np.asarray(scene.mesh.faces, np.int32))
        self.rays = {res: self._views(res) for res in {cfg.rgb_res, cfg.depth_res}}

    def _views(self, res: int) -> np.ndarray:
        """(n_views * res^2, 3) float64 rays at heading 0."""
        cam = camera_rays(res, self.cfg.hfov_deg).astype(np.float64)
        return np.concatenate([cam @ yaw_matrix(-2 * np.pi * i / self.cfg.n_views).T for i in range(self.cfg.n_views)])

    def prepare(self, heading: float) -> dict[int, np.ndarray]:
        """World directions (float32, contiguous) per resolution for one heading (not timed).

        Elementwise (no BLAS matmul: idle BLAS threads spinning on the pinned core would slow the cast).
        """
        c, s = np.cos(heading), np.sin(heading)
        out = {}
        for res, d in self.rays.items():
            x, y, z = d[:, 0], d[:, 1], d[:, 2]
            out[res] = np.ascontiguousarray(np.stack([x * c + z * s, y, z * c - x * s], axis=1), dtype=np.float32)
        return out

    def cast(self, origin: np.ndarray, dirs: dict[int, np.ndarray]) -> None:
        """One embreex cast per resolution (depth-only casts stop at max_depth, as the renderer's)."""
        cfg = self.cfg
        o = np.broadcast_to(origin.astype(np.float32), dirs[cfg.rgb_res].shape)
        self.embree.run(o, dirs[cfg.rgb_res], output=1)
        if cfg.depth_res != cfg.rgb_res:
            d = dirs[cfg.depth_res]
            dists = np.full(len(d), cfg.max_depth, np.float32)  # embreex overwrites it with the hit distances
            self.embree.run(np.broadcast_to(origin.astype(np.float32), d.shape), d, dists=dists, output=1)


def bench(scene: Scene, res: tuple[int, int], poses: list[tuple[np.ndarray, float]], reps: int) -> dict[str, float]:
    """Median and min ms per panorama and of the bare cast of the same rays, and the median paired ratio."""
    cfg = RenderConfig(rgb_res=res[0], depth_res=res[1])
    renderer, bare = Renderer(scene, cfg), BareCaster(scene, cfg)
    renderer.render_panorama(*poses[0], CAMERA_HEIGHT)  # warm the ray caches
    t_render, t_bare = [], []
    for _ in range(reps):
        for pos, heading in poses:
            dirs = bare.prepare(heading)
            origin = pos + [0.0, CAMERA_HEIGHT, 0.0]
            t0 = time.perf_counter()
            bare.cast(origin, dirs)
            t1 = time.perf_counter()
            renderer.render_panorama(pos, heading, CAMERA_HEIGHT)
            t2 = time.perf_counter()
            t_bare.append(t1 - t0)
            t_render.append(t2 - t1)
    r, b = np.array(t_render) * 1e3, np.array(t_bare) * 1e3
    return {"ms": float(np.median(r)), "min_ms": float(r.min()), "bare_ms": float(np.median(b)),
            "bare_min_ms": float(b.min()), "ratio": float(np.median(r / b))}


def main() -> None:
    """Print the table and the BENCH lines."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer poses and repetitions (< 45 s)")
    ap.add_argument("--no-pin", action="store_true", help="do not pin the process to one CPU core")
    args = ap.parse_args()
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    t_start = time.perf_counter()
    scenes = {"apartment": house_near(7_000), "house": house_near(200_000)}
    per_room, reps, max_poses = (1, 2, 3) if args.quick else (3, 5, 24)
    rows = []
    for name, scene in scenes.items():
        poses = camera_poses(scene, per_room, seed=0)[:max_poses]
        print(f"{name}: {scene.scene_id} detail={scene.metadata['config']['detail']} subdivide={scene.metadata['config']['subdivide']}"
              f" faces={len(scene.mesh.faces)} rooms={len(scene.metadata['rooms'])} poses={len(poses)}", flush=True)
        for label, res in RESOLUTIONS.items():
            rows.append((name, len(scene.mesh.faces), label, res, bench(scene, res, poses, reps)))
    print(f"{'scene':10s} {'faces':>7s} {'rgb/depth':>9s} {'pano ms':>8s} {'(min)':>7s} {'bare ms':>8s} {'(min)':>7s} {'ratio':>6s}")
    for name, faces, label, res, m in rows:
        print(f"{name:10s} {faces:7d} {f'{res[0]}/{res[1]}':>9s} {m['ms']:8.2f} {m['min_ms']:7.2f} {m['bare_ms']:8.2f} {m['bare_min_ms']:7.2f} {m['ratio']:6.2f}")
    print("ratio = median over interleaved runs of (panorama time / bare embreex cast time of the same rays)")
    print(f"(pinned to one core: {not args.no_pin}; load average {os.getloadavg()[0]:.1f}; {time.perf_counter() - t_start:.1f} s total)")
    get = {(n, lab): m for n, _, lab, _, m in rows}
    print(f"BENCH pano64_ms={get[('house', '64')]['ms']:.2f} ms")
    print(f"BENCH pano_paper_ms={get[('house', 'paper')]['ms']:.1f} ms")
    print(f"BENCH render_ratio_vs_embree={get[('house', 'paper')]['ratio']:.3f} x")

if __name__ == "__main__":
    main()
