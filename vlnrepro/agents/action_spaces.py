"""The action spaces of docs/experiments.md §1 as frozen descriptions, one registry `action_space(name)`.

An `ActionSpace` only describes; candidates.py builds a decision's candidates, execution.py runs a choice and
oracles.py gives the teacher's choice. Names are public API (`--actions NAME`).

Step limits (docs/experiments.md §1 "a step limit that does not cut off the oracle"):
- `HIGH_LEVEL_MAX_DECISIONS = 20` decisions for select spaces that move a metre or more per decision (`graph`,
  `mp3d-graph`, `predictor`, `predictor-aug`, `fixed-select:D` with D >= 1).
- `LOWLEVEL_MAX_STEPS = 500` actions for low-level spaces (VLN-CE's episode limit; an oracle R2R-CE path of 20 m
  needs ~80 forward steps plus turns, an RxR-CE path of 40 m ~160 plus turns). Select spaces that move less than
  `SHORT_DECISION_DISTANCE` (1 m) per decision (`graph-select`: one 0.25 m step; `fixed-select:0.25`, `:0.5`,
  `:0.75`) get this limit too: 20 decisions of 0.25 m (5 m) would cut off the oracle on most R2R paths.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

from vlnrepro.agents.types import LOWLEVEL, SELECT

HIGH_LEVEL_MAX_DECISIONS = 20
LOWLEVEL_MAX_STEPS = 500
SHORT_DECISION_DISTANCE = 1.0  # metres: select spaces moving less per decision get LOWLEVEL_MAX_STEPS decisions
FORWARD_STEP = 0.25  # metres, every agent's forward sub-step (AgentConfig.forward_step of both presets)
GRAPH_TELEPORT_TURN_DEG = 15.0
GRAPH_TELEPORT_TOLERANCE_DEG = 15.0  # half a view: FORWARD teleports to a neighbour within this of the heading

FIXED_NAMES = ("fixed:D", "fixed-select:D")
PLAIN_NAMES = ("graph", "graph-select", "graph-teleport", "lowlevel", "predictor", "predictor-aug", "mp3d-graph")
ACTION_SPACE_NAMES = PLAIN_NAMES + FIXED_NAMES
_FIXED = re.compile(r"(fixed|fixed-select):(\d+(?:\.\d+)?)")

# where candidates come from / how a choice is executed / which teacher
SOURCES = ("graph", "graph-position", "views", "predictor", "none")
EXECUTIONS = ("teleport", "walk", "physics", "graph-teleport")
ORACLES = ("graph", "continuous", "follower", "graph-follower")


@dataclass(frozen=True)
class ActionSpace:
    """One row of docs/experiments.md §1.

    kind: SELECT (logits over candidates + STOP) or LOWLEVEL (logits over STOP, FORWARD, LEFT, RIGHT).
    source: graph (neighbours of the agent's node), graph-position (neighbours of the node nearest the agent),
      views (the 12 view directions), predictor (NMS waypoints), none (low-level).
    execution: teleport (to the node), walk (turn, then 0.25 m steps with the agent's sliding rule and the
      deadlock escape), physics (low-level simulator steps), graph-teleport (FORWARD = teleport along an edge).
    forward_distance: metres moved by a choice's steps (fixed D; 0.25 for graph-select and lowlevel); None when
      it depends on the candidate (graph nodes, predictor waypoints).
    graph: which graph the space needs ("habitat" constructed graph, "mp3d" raw graph) or None.
    turn_deg: low-level turn angle; None = the dataset agent's (15 deg R2R, 30 deg RxR).
    max_steps: decisions (select) or actions (low-level) before the episode is cut off (module doc).
    """

    name: str
    kind: str
    source: str
    execution: str
    oracle: str
    forward_distance: float | None = None
    graph: str | None = None
    augment: bool = False
    turn_deg: float | None = None
    max_steps: int = HIGH_LEVEL_MAX_DECISIONS

    def __post_init__(self) -> None:
        """Validate the enumerated fields."""
        for field_name, value, allowed in (("kind", self.kind, (SELECT, LOWLEVEL)), ("source", self.source, SOURCES),
                                           ("execution", self.execution, EXECUTIONS), ("oracle", self.oracle, ORACLES)):
            if value not in allowed:
                raise ValueError(f"ActionSpace {self.name!r}: {field_name} {value!r} not in {allowed}")
        if self.max_steps < 1:
            raise ValueError(f"ActionSpace {self.name!r}: max_steps must be >= 1")

    @property
    def needs_graph(self) -> bool:
        """Whether building candidates / executing needs a graph."""
        return self.graph is not None

    @property
    def needs_predictor(self) -> bool:
        """Whether candidates come from the waypoint predictor."""
        return self.source == "predictor"

    @property
    def n_forward_steps(self) -> int | None:
        """0.25 m sub-steps of one FORWARD / one choice, when fixed."""
        return None if self.forward_distance is None else forward_steps(self.forward_distance)


def forward_steps(distance: float) -> int:
    """int(distance / 0.25) forward sub-steps (docs/experiments.md §1: 'int(d / 0.25) steps')."""
    return int(distance / FORWARD_STEP + 1e-9)


def _parse_distance(name: str, text: str) -> float:
    """D of fixed:D / fixed-select:D: a positive multiple of 0.25 m."""
    d = float(text)
    k = d / FORWARD_STEP
    if not (d > 0 and math.isfinite(d) and abs(k - round(k)) < 1e-9):
        raise ValueError(f"action space {name!r}: D must be a positive multiple of {FORWARD_STEP} m, got {text}")
    return d


def _fixed(name: str) -> ActionSpace | None:
    """fixed:D or fixed-select:D, or None when the name is not of that form."""
    m = _FIXED.fullmatch(name)
    if m is None:
        return None
    d = _parse_distance(name, m.group(2))
    canonical = f"{m.group(1)}:{d:g}"
    if m.group(1) == "fixed":
        return ActionSpace(canonical, LOWLEVEL, "none", "physics", "follower", forward_distance=d, max_steps=LOWLEVEL_MAX_STEPS)
    limit = HIGH_LEVEL_MAX_DECISIONS if d >= SHORT_DECISION_DISTANCE else LOWLEVEL_MAX_STEPS
    return ActionSpace(canonical, SELECT, "views", "walk", "continuous", forward_distance=d, max_steps=limit)


def _plain(name: str) -> ActionSpace | None:
    """The action spaces without a parameter."""
    table = {
        "graph": ActionSpace("graph", SELECT, "graph", "teleport", "graph", graph="habitat"),
        "graph-select": ActionSpace("graph-select", SELECT, "graph-position", "walk", "graph", forward_distance=FORWARD_STEP,
                                    graph="habitat", max_steps=LOWLEVEL_MAX_STEPS),
        "graph-teleport": ActionSpace("graph-teleport", LOWLEVEL, "none", "graph-teleport", "graph-follower", graph="habitat",
                                      turn_deg=GRAPH_TELEPORT_TURN_DEG, max_steps=LOWLEVEL_MAX_STEPS),
        "lowlevel": ActionSpace("lowlevel", LOWLEVEL, "none", "physics", "follower", forward_distance=FORWARD_STEP,
                                max_steps=LOWLEVEL_MAX_STEPS),
        "predictor": ActionSpace("predictor", SELECT, "predictor", "walk", "continuous"),
        "predictor-aug": ActionSpace("predictor-aug", SELECT, "predictor", "walk", "continuous", augment=True),
        "mp3d-graph": ActionSpace("mp3d-graph", SELECT, "graph", "teleport", "graph", graph="mp3d"),
    }
    return table.get(name)


def action_space(name: str) -> ActionSpace:
    """The ActionSpace of an docs/experiments.md §1 name (`graph`, `fixed:1`, `fixed-select:0.25`, ...); ValueError if unknown."""
    space = _plain(name) if isinstance(name, str) else None
    if space is None and isinstance(name, str):
        space = _fixed(name)
    if space is None:
        raise ValueError(f"unknown action space {name!r}: expected one of {', '.join(ACTION_SPACE_NAMES)} "
                         "(D a positive multiple of 0.25 m, e.g. fixed:1, fixed-select:0.25)")
    return space


def capped(space: ActionSpace, max_steps: int) -> ActionSpace:
    """The space with its step limit lowered to max_steps (> 0; a profile's cap, e.g. smoke's), else unchanged."""
    if max_steps > 0 and space.max_steps > max_steps:
        return replace(space, max_steps=int(max_steps))
    return space
