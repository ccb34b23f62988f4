"""Named predicates over results tables -> Claim (held / not held + signed margin)."""

from __future__ import annotations

from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from vlnrepro.experiments.results import Claim, interval_text, short_numbers, signed
from vlnrepro.stats import HELD, NOT_HELD, Interval, combine_verdicts
from vlnrepro.stats import verdict as stats_verdict

Predicate = Callable[..., Claim]


def greater(name: str, lhs: float, rhs: float, detail: str = "", tolerance: float = 0.0) -> Claim:
    """Claim 'lhs > rhs' (held when lhs - rhs > -tolerance... strictly: lhs - rhs > tolerance)."""
    margin = float(lhs) - float(rhs)
    return Claim(name, bool(np.isfinite(margin) and margin > tolerance), margin, detail or f"{lhs:.3f} vs {rhs:.3f}")


def less(name: str, lhs: float, rhs: float, detail: str = "", tolerance: float = 0.0) -> Claim:
    """Claim 'lhs < rhs'; margin = rhs - lhs (positive when held)."""
    margin = float(rhs) - float(lhs)
    return Claim(name, bool(np.isfinite(margin) and margin > tolerance), margin, detail or f"{lhs:.3f} vs {rhs:.3f}")


def at_most(name: str, lhs: float, rhs: float, detail: str = "") -> Claim:
    """Claim 'lhs <= rhs'; margin = rhs - lhs."""
    margin = float(rhs) - float(lhs)
    return Claim(name, bool(np.isfinite(margin) and margin >= 0.0), margin, detail or f"{lhs:.3f} vs {rhs:.3f}")


def all_of(name: str, claims: Sequence[Claim], detail: str = "", id: str = "") -> Claim:
    """Claim that every sub-claim holds; margin = the smallest sub-margin (its interval is the combined ci95).

    With bootstrap sub-claims the outcome is three-way (vlnrepro.stats.combine_verdicts)."""
    claims = list(claims)
    if not claims:
        raise ValueError(f"claim {name!r}: all_of needs at least one sub-claim")
    worst = min(claims, key=lambda c: c.margin if np.isfinite(c.margin) else -np.inf)
    parts = "; ".join(part_text(c) for c in claims)
    if not any(c.outcome for c in claims):
        return Claim(name, all(c.held for c in claims), float(worst.margin), detail or parts, id=id)
    outcome = combine_verdicts([c.outcome or (HELD if c.held else NOT_HELD) for c in claims])
    return Claim(name, outcome == HELD, float(worst.margin), detail or parts, outcome, worst.ci95, id)


def part_text(c: Claim) -> str:
    """'name: verdict (margin [lo, hi])', how a sub-claim is shown in its claim's detail."""
    return f"{c.name}: {c.verdict()} ({c.margin:+.3f}{_ci_text(c)})"


def _ci_text(c: Claim) -> str:
    """' [lo, hi]' of a claim with an interval, else ''."""
    return f" [{c.ci95[0]:+.3f}, {c.ci95[1]:+.3f}]" if c.ci95 is not None else ""


def bootstrap_claim(name: str, interval: Interval, detail: str = "", id: str = "") -> Claim:
    """Claim decided by the paired-bootstrap interval of its margin (positive = the claimed side)."""
    outcome = stats_verdict(interval)
    return Claim(name, outcome == HELD, float(interval.estimate), detail, outcome, (interval.lo, interval.hi), id)


def pairwise(name: str, lhs: Mapping[str, float], rhs: Mapping[str, float], op: Predicate = greater) -> Claim:
    """Claim op(lhs[k], rhs[k]) for every shared key k (e.g. every step size)."""
    keys = [k for k in lhs if k in rhs]
    return all_of(name, [op(f"{name} [{k}]", lhs[k], rhs[k]) for k in keys])


def evaluate(checks: Mapping[str, Callable[[], Claim]]) -> list[Claim]:
    """Run named claim checks; a check that fails to compute is reported as not held, with the error."""
    out = []
    for name, check in checks.items():
        try:
            out.append(check())
        except Exception as exc:  # a claim we cannot compute is a claim not shown to hold
            out.append(Claim(name, False, float("nan"), f"could not be evaluated: {type(exc).__name__}: {exc}"))
    return out


def summary(claims: Iterable[Claim]) -> str:
    """One line per claim for printing: verdict, name, margin and 95% interval (3 significant digits), detail."""
    return "\n".join(f"[{c.verdict():>12}] {c.name} (margin {signed(c.margin) or 'NaN'}"
                     f"{' ' + interval_text(*c.ci95) if c.ci95 is not None else ''}) {short_numbers(c.detail)}" for c in claims)
