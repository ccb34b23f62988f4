"""Benchmark episodes: R2R-CE schema, path constraints, splits by house, ground truth, cache, determinism."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from vlnrepro.config import load_profile
from vlnrepro.data.benchmark_episodes import (
    PathConfig,
    build_benchmark_episodes,
    split_paths,
    split_sizes,
)
from vlnrepro.data.dataset_stats import comparison_table, format_samples, split_stats
from vlnrepro.data.episodes import load_episode_file, load_episodes, load_gt
from vlnrepro.data.instructions import room_index
from vlnrepro.data.tokenize import decode_words
from vlnrepro.environment.rotation import quaternion_to_heading
from vlnrepro.metrics import path_length
from vlnrepro.scenes import HouseConfig, benchmark_scene_ids, get_scene


@pytest.fixture(scope="module")
def profile():
    """Smoke profile cut to 4 houses and a few episodes (fast)."""
    p = load_profile("smoke")
    return dataclasses.replace(
        p,
        scenes=dataclasses.replace(p.scenes, n_train=2, n_val_unseen=1, n_test=1),
        episodes=dataclasses.replace(p.episodes, r2r_train=12, r2r_val_seen=6, r2r_val_unseen=5, r2r_test=6,
                                     rxr_train=6, rxr_val_unseen=3),
    )


@pytest.fixture(scope="module")
def built(profile, tmp_path_factory):
    """Both styles built once into a temporary folder."""
    out = tmp_path_factory.mktemp("bench")
    return out, {style: build_benchmark_episodes(profile, out, seed=0, style=style) for style in ("r2r", "rxr")}


def _load(paths: dict) -> dict:
    return {split: load_episodes(p) for split, p in paths.items()}


def test_schema_matches_r2r_ce_and_loads(built, profile) -> None:
    out, files = built
    for style, paths in files.items():
        assert set(paths) == set(split_sizes(profile, style))
        for split, path in paths.items():
            episodes, vocab = load_episode_file(path)
            assert len(episodes) == split_sizes(profile, style)[split]
            assert set(vocab) == {"word_list", "word2idx_dict", "stoi", "itos", "num_vocab", "UNK_INDEX", "PAD_INDEX"}
            with gzip.open(path) as fh:
                rec = json.load(fh)["episodes"][0]
            assert set(rec) == {"episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "info",
                                "goals", "instruction", "reference_path"}
            assert set(rec["instruction"]) == {"instruction_text", "instruction_tokens"} and rec["goals"][0]["radius"] == 3.0
            for ep in episodes:
                assert ep.scene_id == f"bench/{ep.scan}" and len(ep.instruction_tokens) == 200
                assert decode_words(ep.instruction_tokens, vocab)[:3] != []
                q = ep.start_rotation
                assert q[0] == 0 and q[2] == 0 and abs(np.linalg.norm(q) - 1) < 1e-9
                assert np.allclose(ep.start_position, ep.reference_path[0]) and np.allclose(ep.goal_position, ep.reference_path[-1])
            bert = load_episodes(split_paths(out, style, [split])[split]["bertidx"])
            assert [e.instruction_text for e in bert] == [e.instruction_text for e in episodes]
            assert all(e.instruction_tokens[0] == 101 and len(e.instruction_tokens) == (80 if style == "r2r" else 200) for e in bert)


def test_trajectories_share_three_instructions(built) -> None:
    for style, paths in built[1].items():
        for split, episodes in _load(paths).items():
            by_traj: dict = {}
            for ep in episodes:
                by_traj.setdefault(ep.trajectory_id, []).append(ep)
            for group in by_traj.values():
                assert len(group) <= 3
                assert len({e.instruction_text for e in group}) == len(group)
                assert all(np.array_equal(e.reference_path, group[0].reference_path) and e.scene_id == group[0].scene_id for e in group)
            assert sum(len(g) == 3 for g in by_traj.values()) >= len(by_traj) - 1


def test_ids_unique_across_splits(built) -> None:
    for paths in built[1].values():
        ids = [e.episode_id for eps in _load(paths).values() for e in eps]
        assert len(ids) == len(set(ids))


def test_r2r_path_constraints(built) -> None:
    cfg = PathConfig()
    for episodes in _load(built[1]["r2r"]).values():
        for ep in episodes:
            assert cfg.r2r_nodes[0] <= len(ep.reference_path) <= cfg.r2r_nodes[1]
            assert cfg.r2r_length[0] - 1e-6 <= path_length(ep.reference_path) <= cfg.r2r_length[1] + 1e-6
            assert cfg.r2r_length[0] <= ep.geodesic_distance <= cfg.r2r_length[1]


def test_rxr_paths_are_long_multi_room_and_not_shortest(built, profile) -> None:
    cfg = PathConfig()
    house_cfg = HouseConfig.from_profile(profile.scenes)
    for episodes in _load(built[1]["rxr"]).values():
        for ep in episodes:
            length = path_length(ep.reference_path)
            assert cfg.rxr_length[0] - 1e-6 <= length <= cfg.rxr_length[1] + 1e-6
            assert length >= ep.geodesic_distance + 0.5 and ep.geodesic_distance >= cfg.rxr_min_geodesic
            rooms = get_scene(ep.scan, built[0] / "cache" / "scenes", house_cfg).metadata["rooms"]
            visited = set(room_index(ep.reference_path[:, [0, 2]], rooms).tolist()) - {-1}
            assert len(visited) >= cfg.rxr_min_rooms


def test_splits_by_house_without_overlap(built, profile) -> None:
    houses = benchmark_scene_ids(profile.scenes)
    for style, paths in built[1].items():
        eps = _load(paths)
        scans = {split: {e.scan for e in episodes} for split, episodes in eps.items()}
        assert scans["train"] <= set(houses["train"]) and scans["val_unseen"] <= set(houses["val_unseen"])
        assert not scans["train"] & scans["val_unseen"]
        if style == "r2r":
            assert scans["val_seen"] <= set(houses["train"]) and scans["test"] <= set(houses["test"])
            assert not (scans["train"] | scans["val_unseen"]) & scans["test"]
            ends = lambda e: (e.scan, tuple(np.round(e.reference_path[0], 4)), tuple(np.round(e.reference_path[-1], 4)))  # noqa: E731
            assert not {ends(e) for e in eps["train"]} & {ends(e) for e in eps["val_seen"]}


def test_ground_truth_follows_the_reference_path(built) -> None:
    out, files = built
    for style, paths in files.items():
        for split in paths:
            episodes = load_episodes(paths[split])
            gt = load_gt(split_paths(out, style, [split])[split]["gt"])
            assert set(gt) == {e.episode_id for e in episodes}
            for ep in episodes:
                g = gt[ep.episode_id]
                assert g["forward_steps"] == len(g["locations"]) - 1 == int((g["actions"] == 1).sum())
                assert g["actions"][-1] == 0 and np.linalg.norm(g["locations"][0][[0, 2]] - ep.start_position[[0, 2]]) < 0.05
                assert np.linalg.norm(g["locations"][-1][[0, 2]] - ep.goal_position[[0, 2]]) <= PathConfig().max_gt_error
                steps = np.linalg.norm(np.diff(g["locations"][:, [0, 2]], axis=0), axis=1)
                assert (steps <= 0.25 + 1e-6).all()
                # every reference node is passed within ~1 m
                d = np.linalg.norm(ep.reference_path[:, None, [0, 2]] - g["locations"][None, :, [0, 2]], axis=2).min(axis=1)
                assert (d <= 1.0).all(), d


def test_start_heading_is_random(built) -> None:
    headings = [quaternion_to_heading(e.start_rotation) for e in load_episodes(built[1]["r2r"]["train"])]
    assert np.std(headings) > 0.5


def test_cache_reused_and_build_deterministic(built, profile, tmp_path) -> None:
    out, files = built
    before = {p: p.stat().st_mtime_ns for p in files["r2r"].values()}
    again = build_benchmark_episodes(profile, out, seed=0, style="r2r")
    assert again == files["r2r"] and {p: p.stat().st_mtime_ns for p in again.values()} == before
    fresh = build_benchmark_episodes(profile, tmp_path, seed=0, style="r2r", cache_dir=out / "cache")
    assert fresh["train"].read_bytes() == files["r2r"]["train"].read_bytes()


def test_dataset_stats(built) -> None:
    files = built[1]["r2r"]
    table = comparison_table(files, data_root=None)
    assert list(table.index) == [f"benchmark/{s}" for s in files]
    train = load_episodes(files["train"])
    row = split_stats(train)
    assert row["episodes"] == len(train) and row["trajectories"] == len({e.trajectory_id for e in train})
    assert 4 <= row["nodes_per_path"] <= 7 and 5 <= row["path_length_m"] <= 20 and row["houses"] <= 2
    assert format_samples(train, 3).count("\n") == 2


@pytest.mark.skipif(not Path("../shared/data").exists(), reason="needs ../shared/data")
def test_dataset_stats_real_r2r_ce(built) -> None:
    table = comparison_table(built[1]["r2r"], data_root="../shared/data")
    real = table.loc["R2R-CE/val_unseen"]
    assert real["episodes"] == 1839 and real["houses"] == 11 and 20 < real["words_mean"] < 35
