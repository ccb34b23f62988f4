"""The `random` control agent (docs/experiments.md §3): uniform over the candidates incl. STOP, or the 4 low-level actions."""

from __future__ import annotations

import numpy as np

from vlnrepro.agents.action_spaces import ActionSpace
from vlnrepro.agents.types import N_LOWLEVEL, SELECT, Candidates


def random_action(space: ActionSpace, candidates: Candidates | None, rng: np.random.Generator) -> int:
    """A uniform choice from an explicit generator: index 0..K (K = STOP) for select spaces, else an action 0..3."""
    if space.kind == SELECT:
        if candidates is None:
            raise ValueError(f"random_action: select action space {space.name!r} needs the candidates")
        return int(rng.integers(0, candidates.k + 1))
    return int(rng.integers(0, N_LOWLEVEL))
