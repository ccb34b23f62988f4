"""Benchmark: the agents' observation path and the exact inference time per episode, low-level vs predictor waypoints.

- obs_*: exact render + encode vs a feature-lattice lookup at the same poses (benchmarks/observations.py, --quick
  room): the fast observation path of the agents.
- episode_time_ratio_lowlevel_vs_predictor: seconds per episode of *exact* inference (render + encode every
  decision, the predictor's heatmap + NMS for predictor candidates, the CMA network's forward, execution), same
  episodes, one process, one torch thread. Both agents execute the oracle's choices (a stand-in for a trained agent,
  so episode lengths are those of a successful agent), while every network forward is still computed: the paper
  reports 2.61 s vs 0.55 s per episode (4.7x). Networks and predictor are untrained (same cost as trained ones).
  The room: 12 x 5 m with two obstacles, 64 px views (the full profile), episodes of ~9 m.

Usage: python benchmarks/agents.py [--quick]   (--quick: 3 episodes; default 8)
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from vlnrepro.agents.action_spaces import action_space
from vlnrepro.agents.networks import PolicyConfig, build_policy
from vlnrepro.agents.types import Observation
from vlnrepro.config import load_profile
from vlnrepro.data.episodes import Episode
from vlnrepro.encoders import DepthEncoderConfig, PanoramaEncoder, RGBEncoder, make_depth_encoder
from vlnrepro.environment import R2R_AGENT, Env
from vlnrepro.environment.renderer import RenderConfig, Renderer
from vlnrepro.predictor.api import WaypointPredictor
from vlnrepro.predictor.models import build_model, model_config_for_profile
from vlnrepro.predictor.nms import NMSConfig
from vlnrepro.scenes.primitives import box_room
from vlnrepro.training.engine import BatchConfig, run_batch
from vlnrepro.training.world import EpisodeTask


class RoomWorld:
    """One room, exact observations, straight-ish episodes between its corners."""

    def __init__(self, n_episodes: int):
        prof = load_profile("full")
        self.scene = box_room(12.0, 5.0, obstacles=[((3.5, 0.0, 1.0), (4.5, 1.0, 3.0)), ((7.5, 0.0, 2.0), (8.5, 1.0, 4.2))],
                              scene_id="bench_room")
        self.encoder = PanoramaEncoder(RGBEncoder(), make_depth_encoder(DepthEncoderConfig(input_size=64), 0))
        self.renderer = Renderer(self.scene, RenderConfig.from_env(prof.env))
        self.navmesh = Env(self.scene, R2R_AGENT, prof.env).navmesh
        self.prof, self.n = prof, n_episodes
        self.envs: dict[int, Env] = {}

    def env(self, scene_id: str, slot: int = 0) -> Env:
        if slot not in self.envs:
            self.envs[slot] = Env(self.scene, R2R_AGENT, self.prof.env, navmesh=self.navmesh)
        return self.envs[slot]

    def graph(self, scene_id: str, kind):
        return None

    def observe(self, scene_id: str, env: Env) -> Observation:
        s = env.state
        f = self.encoder.encode(self.renderer.render_panorama(s.position, s.heading, R2R_AGENT.camera_height))
        return Observation(np.asarray(f["rgb"], np.float32), np.asarray(f["depth"], np.float32), s.position, s.heading)

    def tasks(self) -> list[EpisodeTask]:
        rng = np.random.default_rng(0)
        out = []
        for i in range(self.n):
            start = np.array([1.0, 0.0, rng.uniform(1.0, 4.0)])
            goal = np.array([10.5, 0.0, rng.uniform(1.0, 4.0)])
            h = rng.uniform(-np.pi, np.pi)
            ep = Episode(i, i, "bench_room", start, np.array([0.0, np.sin(h / 2), 0.0, np.cos(h / 2)]), "go", None, ((goal, 3.0),))
            out.append(EpisodeTask(ep, goal, np.stack([start, goal]), np.array([2, 3, 4, 0], np.int64)))
        return out


def seconds_per_episode(world: RoomWorld, space_name: str, predictor: WaypointPredictor | None) -> tuple[float, float]:
    """(seconds per episode, mean decisions) of exact inference, one episode at a time."""
    space = action_space(space_name)
    torch.manual_seed(0)
    policy = build_policy("cma", space.kind, PolicyConfig(vocab_size=16, rgb_dim=1280, depth_dim=world.encoder.dims["depth"])).eval()
    t0, decisions = time.perf_counter(), []
    with torch.no_grad():
        for task in world.tasks():
            _, out = run_batch([task], space, world, BatchConfig("network", True, 1.0), np.random.default_rng(0), policy, predictor)
            decisions.append(out[0].stats["decisions"])
    return (time.perf_counter() - t0) / len(decisions), float(np.mean(decisions))


def main() -> None:
    """Print the measurements and the BENCH lines."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    obs = subprocess.run([sys.executable, str(Path(__file__).with_name("observations.py")), "--quick"], capture_output=True, text=True)
    lines = [ln for ln in obs.stdout.splitlines() if ln.startswith("BENCH obs_")]
    if obs.returncode != 0 or len(lines) < 3:
        raise SystemExit(f"benchmarks/observations.py failed:\n{obs.stderr[-2000:]}")
    world = RoomWorld(3 if args.quick else 8)
    cfg = model_config_for_profile("full", 1280, world.encoder.dims["depth"])
    torch.manual_seed(0)
    predictor = WaypointPredictor(build_model("transformer", cfg), NMSConfig(threshold=-math.inf))  # always 5 waypoints
    low, low_dec = seconds_per_episode(world, "lowlevel", None)
    pred, pred_dec = seconds_per_episode(world, "predictor", predictor)
    print(f"lowlevel: {low:.2f} s / episode ({low_dec:.0f} decisions); predictor: {pred:.2f} s / episode ({pred_dec:.1f} decisions)")
    for line in lines:
        print(line)
    print(f"BENCH episode_seconds_lowlevel={low:.3f} s")
    print(f"BENCH episode_seconds_predictor={pred:.3f} s")
    print(f"BENCH episode_time_ratio_lowlevel_vs_predictor={low / pred:.2f} x")


if __name__ == "__main__":
    main()
