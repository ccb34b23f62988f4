"""The shuffle of diagnostics/instruction_permutation_probe.py: another path's instruction, from the same house."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PROBE = Path(__file__).resolve().parents[1] / "diagnostics" / "instruction_permutation_probe.py"


def _probe():
    spec = importlib.util.spec_from_file_location("instruction_permutation_probe", PROBE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@dataclass(frozen=True)
class Ep:
    episode_id: str
    scene_id: str
    trajectory_id: str


@dataclass(frozen=True)
class Task:
    episode: Ep
    tokens: np.ndarray


def _tasks() -> list[Task]:
    out = []
    for scene, paths in (("a", 3), ("b", 2), ("c", 1)):  # house c has one path: nothing to swap with
        for p in range(paths):
            for k in range(3):  # three instructions per path, as in the RxR benchmark
                eid = f"{scene}{p}{k}"
                out.append(Task(Ep(eid, scene, f"{scene}{p}"), np.array([len(out)], np.int64)))
    return out


def test_each_episode_gets_another_paths_instruction_from_its_house() -> None:
    probe = _probe()
    tasks = _tasks()
    owner = {tuple(t.tokens): t.episode for t in tasks}
    shuffled, alone = probe.shuffled_instructions(tasks, seed=0)
    assert alone == 3 and len(shuffled) == len(tasks)
    for own, new in zip(tasks, shuffled):
        assert new.episode == own.episode  # start, goal, reference: the episode's own
        donor = owner[tuple(new.tokens)]
        if own.episode.scene_id == "c":
            assert donor == own.episode
        else:
            assert donor.scene_id == own.episode.scene_id and donor.trajectory_id != own.episode.trajectory_id
    again, _ = probe.shuffled_instructions(tasks, seed=0)
    assert all(np.array_equal(x.tokens, y.tokens) for x, y in zip(shuffled, again))  # seeded
    other, _ = probe.shuffled_instructions(tasks, seed=1)
    assert not all(np.array_equal(x.tokens, y.tokens) for x, y in zip(shuffled, other))


def test_summary_is_in_percent_but_the_distance() -> None:
    probe = _probe()
    stats = {"1": {"success": 1.0, "spl": 0.5, "ndtw": 0.8, "distance_to_goal": 2.0},
             "2": {"success": 0.0, "spl": 0.0, "ndtw": 0.4, "distance_to_goal": 6.0}}
    s = probe.summary(stats)
    assert (s["SR"], s["SPL"], s["NE"]) == (50.0, 25.0, 4.0)
    assert abs(s["nDTW"] - 60.0) < 1e-9
