"""diagnostics/export_follow_check.py: its summary counts the decisions no candidate reproduces, on real tiny-world
evaluations followed without a policy."""

from __future__ import annotations

from vlnrepro.experiments import walkthrough as wk

from test_trajectories import evaluated  # noqa: F401  (the tiny world's three agents evaluated by the engine)


def test_an_evaluation_follows_unpinned_and_a_shifted_one_is_counted(diagnostic, evaluated) -> None:  # noqa: F811
    check = diagnostic("export_follow_check")
    world, agents, tasks, stats, paths = evaluated
    space, by_id = agents["4"][0], {str(t.episode.episode_id): t for t in tasks}
    eids = sorted(paths["4"])[:3]
    own = [wk.record_episode(world, by_id[e], space, path=paths["4"][e]) for e in eids]
    summary = check.follow_summary(own, paths["4"], stats["4"])
    assert summary["episodes"] == summary["unpinned episodes"] == summary["same path"] == summary["same stats"] == 3
    assert summary["pinned decisions"] == 0 and summary["decisions with candidates"] > 0 and summary["pinned %"] == 0.0
    shifted = {e: [dict(p, position=[p["position"][0] + 0.01 * (k > 0), *p["position"][1:]]) for k, p in enumerate(paths["4"][e])]
               for e in eids}
    moved = [wk.record_episode(world, by_id[e], space, path=shifted[e]) for e in eids]
    other = check.follow_summary(moved, shifted, stats["4"])
    assert other["same path"] == 3 and other["pinned decisions"] >= 1 and other["unpinned episodes"] < 3
    assert other["pinned %"] == 100.0 * other["pinned decisions"] / other["decisions with candidates"]
