"""diagnostics/training_time_breakdown.py: its timed wrappers count what they wrap and put the originals back."""

from __future__ import annotations

import types

import pytest


class _Thing:
    def act(self, x: int) -> int:
        return x + 1

    def depth(self, n: int) -> int:
        return 0 if n == 0 else 1 + self.depth(n - 1)


def test_wrapped_parts_are_counted_and_the_originals_put_back(diagnostic) -> None:
    tb = diagnostic("training_time_breakdown")
    module = types.ModuleType("fake_engine")
    module.step = lambda x: 2 * x
    thing = _Thing()
    original_step, original_act = module.step, _Thing.act
    targets = {"execution": (module, "step"), "teacher": (_Thing, "act"), "instruction": (thing, "depth")}
    with tb.timed_parts(tb.PartTimer(), targets) as timer:
        assert module.step is not original_step and _Thing.act is not original_act
        assert [module.step(3), thing.act(1), _Thing().act(5), thing.depth(4)] == [6, 2, 6, 4]  # results pass through
    assert dict(timer.calls) == {"execution": 1, "teacher": 2, "instruction": 1}  # the recursion counted once
    assert all(s >= 0.0 for s in timer.seconds.values()) and set(timer.seconds) == set(timer.calls)
    assert module.step is original_step and _Thing.act is original_act
    assert "depth" not in vars(thing)  # the instance attribute is gone, the class method shows again


def test_originals_come_back_when_the_block_raises(diagnostic) -> None:
    tb = diagnostic("training_time_breakdown")
    original = _Thing.act
    with pytest.raises(RuntimeError):
        with tb.timed_parts(tb.PartTimer(), {"teacher": (_Thing, "act")}):
            raise RuntimeError("batch failed")
    assert _Thing.act is original


def test_batch_line_puts_the_untimed_rest_in_other(diagnostic) -> None:
    tb = diagnostic("training_time_breakdown")
    timer = tb.PartTimer()
    timer.seconds.update(observe=1.0, policy_forward=3.0)
    line = tb.batch_line(timer, unroll_s=5.0, backward_s=5.0, extra={"decisions": 7})
    assert line["parts_s"]["other"] == pytest.approx(1.0) and line["parts_s"]["backward"] == 5.0
    assert line["seconds"] == 10.0 and line["share_pct"]["policy_forward"] == 30.0
    assert sum(line["share_pct"].values()) == pytest.approx(100.0)
    total = tb.sum_lines([line, line])
    assert (total["batches"], total["decisions"], total["seconds"]) == (2, 14, 20.0)
    assert total["share_pct"] == line["share_pct"]


def test_every_engine_part_it_times_exists(diagnostic) -> None:
    from vlnrepro.training.world import World

    tb = diagnostic("training_time_breakdown")
    world = object.__new__(World)  # only its type is read
    policy = types.SimpleNamespace(encode_instruction=lambda tokens, mask: tokens)
    targets = tb.engine_targets(world, policy)
    assert set(targets) == set(tb.PARTS)
    missing = [f"{part}: {name}" for part, (owner, name) in targets.items() if not callable(getattr(owner, name, None))]
    assert missing == []  # a renamed engine function would leave that part untimed
