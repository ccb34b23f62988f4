"""Paired bootstrap and three-way verdicts on constructed data."""

import numpy as np
import pytest

from vlnrepro.experiments.claims import all_of, bootstrap_claim, greater
from vlnrepro.stats import Interval, bootstrap, bootstrap_all, combine_verdicts, mean, ratio, verdict


def test_verdicts_clear_win_clear_loss_tie() -> None:
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 1, 400)
    win, loss, tie = bootstrap(mean(noise + 1.0), 400, 2000, 1), bootstrap(mean(noise - 1.0), 400, 2000, 1), bootstrap(mean(noise - noise.mean()), 400, 2000, 1)
    assert verdict(win) == "held" and verdict(loss) == "not held" and verdict(tie) == "inconclusive"
    assert win.lo < win.estimate < win.hi and tie.lo < 0 < tie.hi


def test_interval_matches_the_normal_approximation_and_is_seeded() -> None:
    x = np.random.default_rng(1).normal(0.3, 2.0, 2000)
    iv = bootstrap(mean(x), len(x), 4000, 7)
    half = 1.96 * x.std() / np.sqrt(len(x))
    assert iv.estimate == pytest.approx(x.mean())
    assert iv.hi - iv.lo == pytest.approx(2 * half, rel=0.1)
    assert bootstrap(mean(x), len(x), 4000, 7) == iv


def test_paired_ratio_uses_the_same_draws_for_both_arms() -> None:
    den = np.full(50, 2.0)
    a, b = np.arange(50.0), np.arange(50.0) + 0.5  # b is a plus a constant per unit: the paired difference is exact
    iv = bootstrap_all({"d": lambda idx: ratio(b, den)(idx) - ratio(a, den)(idx)}, 50, 500, 0)["d"]
    assert iv.lo == pytest.approx(0.25) and iv.hi == pytest.approx(0.25)


def test_claims_combine_three_ways() -> None:
    held = bootstrap_claim("a", Interval(1.0, 0.5, 1.5, 10, 100))
    incon = bootstrap_claim("b", Interval(0.1, -0.5, 0.7, 10, 100))
    lost = bootstrap_claim("c", Interval(-1.0, -1.5, -0.5, 10, 100))
    assert (held.held, held.verdict(), held.ci95) == (True, "held", (0.5, 1.5))
    assert not incon.held and incon.verdict() == "inconclusive"
    assert all_of("x", [held, incon]).verdict() == "inconclusive"
    assert all_of("x", [held, incon, lost]).verdict() == "not held"
    both = all_of("x", [held, held], id="T.x")
    assert both.held and both.id == "T.x" and both.record()["verdict"] == "held"
    assert combine_verdicts([]) == "not held"
    old = all_of("y", [greater("g", 2.0, 1.0)])  # claims without intervals keep the old two-way verdict
    assert old.held and old.verdict() == "held" and old.ci95 is None


def test_claims_round_trip_through_their_records() -> None:
    from vlnrepro.experiments.results import Claim

    boot = bootstrap_claim("a", Interval(1.0, 0.5, 1.5, 10, 100), "d", id="X.a")
    plain = greater("g", 1.0, 2.0)
    assert Claim.from_record(boot.record()) == boot and Claim.from_record(plain.record()) == plain
    legacy = {"name": "old", "held": True, "margin": 0.2, "detail": ""}  # claims.json written before verdicts
    assert Claim.from_record(legacy).verdict() == "held"
