"""Result files of a profile: tables (CSV + Markdown), figures.json and claims.json, merged atomically."""

from __future__ import annotations

import fcntl
import json
import math
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np
import pandas as pd

from vlnrepro.io_utils import atomic_write_json, atomic_write_text, read_json

FIGURES_FILE = "figures.json"
CLAIMS_FILE = "claims.json"
NOT_RUN_FILE = "claims_not_run.json"  # per notebook: its claims still missing rows, as the notebook printed them
NOT_RUN_NOTE = re.compile(r"^(\S+) \((needs rows .*)\)$")  # '<id> (needs rows ...[; judged without them: ...])'
HELD, NOT_HELD, INCONCLUSIVE, NOT_RUN = "held", "not held", "inconclusive", "not run"  # the verdict spellings
# a sub-claim as claims.part_text writes it into its claim's detail: 'name: verdict (margin[ [lo, hi]])'
PART = re.compile(r"^(?P<name>.+): (?P<verdict>held|not held|NOT held|inconclusive) \((?P<margin>[^ \[\]()]+)"
                  r"(?: \[(?P<lo>[^ ,\[\]]+), (?P<hi>[^ ,\[\]]+)\])?\)$")
# a number in running text (not part of a word, a hex digest, a row id '#10' or a version 'v1.2')
NUMBER = re.compile(r"(?<![\w.#])[+-]?\d+(?:\.\d+)?(?!\w|\.\d)")


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims checked on our results: held or not, with a signed margin.

    Claims decided by a paired bootstrap also carry `outcome` ('held' / 'not held' / 'inconclusive', see
    vlnrepro.stats.verdict), the 95% interval `ci95` of the margin, and an `id` (docs/experiments.md §6 ids).
    `held` is True only for the outcome 'held'.
    """

    name: str
    held: bool
    margin: float
    detail: str = ""
    outcome: str = ""
    ci95: tuple[float, float] | None = None
    id: str = ""

    def verdict(self) -> str:
        """The bootstrap outcome when there is one, else 'held' or 'not held'."""
        if self.outcome:
            return self.outcome
        return HELD if self.held else NOT_HELD

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> "Claim":
        """A Claim from its claims.json entry (inverse of record; entries written before verdicts existed too)."""
        verdict = rec.get("verdict", "")
        outcome = verdict if verdict in ("held", "not held", "inconclusive") and rec.get("ci95") is not None else ""
        ci = rec.get("ci95")
        margin = rec.get("margin", float("nan"))
        return cls(str(rec["name"]), bool(rec["held"]), float(margin) if margin is not None else float("nan"),
                   str(rec.get("detail", "")), outcome, tuple(ci) if ci is not None else None, str(rec.get("id", "")))

    def record(self) -> dict[str, Any]:
        """The claims.json entry: name, held, margin, detail, verdict, ci95, id, and why (claim_why of the others)."""
        rec = {"name": self.name, "held": bool(self.held), "margin": self.margin, "detail": self.detail,
               "verdict": self.verdict(), "ci95": list(self.ci95) if self.ci95 is not None else None, "id": self.id}
        return rec | {"why": claim_why(rec)}


def short(x: Any, digits: int = 3) -> str:
    """A number with `digits` significant digits, no exponent ('' for None / NaN; a whole number below 10,000 exactly;
    from 10,000 on in thousands, 12345 -> '12.3k')."""
    if x is None or isinstance(x, str):
        return "" if x is None else x
    x = float(x)
    if not math.isfinite(x):
        return "" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if x == 0:
        return "0"
    if abs(x) >= 10_000:
        return short(x / 1000, digits) + "k"
    if abs(x) >= 10 ** digits and x == int(x):  # a count below 10,000 exactly: 2799, not 2800
        return str(int(x))
    r = float(f"{x:.{digits - 1}e}")  # rounded first: 99.96 -> 100, not 100.0
    return f"{r:.{max(0, digits - 1 - int(math.floor(math.log10(abs(r)))))}f}"


def signed(x: Any, digits: int = 3) -> str:
    """short(x) with its sign ('+1.23', '-0.5', '0')."""
    text = short(x, digits)
    return text if not text or text.startswith("-") or text == "0" else f"+{text}"


def significant_digits(token: str) -> int:
    """How many significant digits a written number shows ('0.0450' 3, '1800' 2, '+23.000' 5)."""
    digits = token.lstrip("+-").replace(".", "").lstrip("0")
    return len(digits if "." in token else digits.rstrip("0")) or 1


def short_numbers(text: str, most: int = 4, digits: int = 3) -> str:
    """text with every number of more than `most` significant digits written with `digits` (short / signed)."""
    def fix(m: re.Match[str]) -> str:
        token = m.group(0)
        if significant_digits(token) <= most:
            return token
        big = "." not in token and abs(float(token)) >= 10_000  # a count: in thousands with `most` digits, 10819 -> 10.82k
        return (signed if token.startswith("+") else short)(float(token), most if big else digits)

    return NUMBER.sub(fix, text)


def spelled(verdict: str) -> str:
    """A verdict in the one spelling ('NOT held', written before it, -> 'not held')."""
    return NOT_HELD if verdict.lower() == NOT_HELD else verdict


def verdict_of(rec: Mapping[str, Any]) -> str:
    """A claims.json entry's verdict (spelled; entries without one: held or not held from `held`)."""
    return spelled(str(rec.get("verdict") or (HELD if rec.get("held") else NOT_HELD)))


def restate(value: Any) -> str:
    """signed(value); a number given as text (parsed from a detail) never gets more decimals than it was written with."""
    text = signed(_number(value))
    if isinstance(value, str) and "." in text:
        written = len(value.split(".")[1]) if "." in value else 0
        if len(text.split(".")[1]) > written:
            text = f"{float(text):+.{written}f}"
    return text


def interval_text(lo: Any, hi: Any) -> str:
    """'[lo, hi]' with 3 significant digits, signed ('' without an interval)."""
    if lo is None or hi is None:
        return ""
    return f"[{restate(lo)}, {restate(hi)}]"


def _number(value: Any) -> float:
    """A claims.json number (NaN for None and the strings 'nan' / 'inf' that _clean writes)."""
    try:
        return float(value) if value is not None else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def against_zero(verdict: str, margin: Any, lo: Any = None, hi: Any = None) -> str:
    """How a margin (and its 95% interval) stands against zero, every claim's threshold: 'margin -10.8, 95% interval
    [-15.0, -6.64] below 0' (numbers given as text, parsed from a detail, restated: restate)."""
    m = _number(margin)
    text = f"margin {restate(margin) if math.isfinite(m) else 'NaN'}"
    if lo is not None and hi is not None:
        return f"{text}, 95% interval {interval_text(lo, hi)} " + {NOT_HELD: "below 0", INCONCLUSIVE: "contains 0"}.get(verdict, "above 0")
    return f"{text} " + ("above 0" if verdict == HELD else "not above 0")


def claim_why(rec: Mapping[str, Any]) -> str:
    """One line on why a claims.json entry is not held or inconclusive ('' when held), from its own fields: the
    sub-claims of its detail (claims.part_text) that are not held, not held first, each with its margin and interval
    against zero, then the detail's other notes (runs timed elsewhere, mixed predictor exports, a seed check); a claim
    without sub-claims: its margin and interval against zero and its detail. Numbers with at most 4 significant digits."""
    verdict = verdict_of(rec)
    if verdict == HELD:
        return ""
    detail = str(rec.get("detail", "") or "")
    if detail.startswith("could not be evaluated"):
        return short_numbers(detail)
    segments = [s for s in detail.split("; ") if s]
    parts = [m for s in segments if (m := PART.match(s))]
    failing = sorted((m for m in parts if spelled(m["verdict"]) != HELD), key=lambda m: spelled(m["verdict"]) != NOT_HELD)
    if failing:
        notes = [s for s in segments if not PART.match(s)]
        text = "; ".join([f"{m['name']}: {spelled(m['verdict'])} ({against_zero(spelled(m['verdict']), m['margin'], m['lo'], m['hi'])})"
                          for m in failing] + notes)
    else:
        ci = rec.get("ci95")
        lo, hi = (ci[0], ci[1]) if isinstance(ci, (list, tuple)) else (None, None)
        text = against_zero(verdict, rec.get("margin"), lo, hi) + (f": {detail}" if detail else "")
    return short_numbers(text)


def with_why(claims_json: Mapping[str, list[dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    """claims.json content with every entry's `why` (claim_why; kept when there) and its verdict in the one spelling."""
    return {nb: [{**c, "verdict": verdict_of(c), "why": c["why"] if "why" in c else claim_why(c)} for c in claims]
            for nb, claims in claims_json.items()}


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Exclusive inter-process lock on path.lock (one writer at a time)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _clean(value: Any) -> Any:
    """JSON-friendly version of numpy / pandas values (NaN and inf kept as strings)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.generic,)):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return value


def merge_json(path: str | Path, key: str, value: Any) -> dict[str, Any]:
    """Set path[key] = value in a JSON object file, under a lock, written atomically; returns the whole object."""
    path = Path(path)
    with _locked(path):
        data = read_json(path) if path.exists() else {}
        data[key] = _clean(value)
        atomic_write_json(path, dict(sorted(data.items())))
    return data


def record_figures(output_dir: str | Path, notebook: str, figures: dict[str, Any]) -> dict[str, Any]:
    """Record a notebook's headline numbers under its own name in <output_dir>/figures.json."""
    return merge_json(Path(output_dir) / FIGURES_FILE, notebook, figures)


def record_claims(output_dir: str | Path, notebook: str, claims: Iterable[Claim],
                  not_run: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """Record a notebook's claim verdicts under its own name in <output_dir>/claims.json; returns them. With
    `not_run` (its claims missing rows, '<id> (needs rows ...)'), those notes go to claims_not_run.json (other notes,
    such as splits not built, are left out)."""
    rows = [c.record() for c in claims]
    merge_json(Path(output_dir) / CLAIMS_FILE, notebook, rows)
    if not_run is not None:
        merge_json(Path(output_dir) / NOT_RUN_FILE, notebook, [n for n in not_run if NOT_RUN_NOTE.match(n)])
    return rows


def load_results(output_dir: str | Path, which: str = CLAIMS_FILE) -> dict[str, Any]:
    """Read claims.json or figures.json of a profile (empty when absent)."""
    path = Path(output_dir) / which
    return read_json(path) if path.exists() else {}


def claims_frame(claims: Iterable[Claim]) -> pd.DataFrame:
    """Claims as a printable table."""
    return pd.DataFrame(
        [{"claim": c.name, "verdict": c.verdict(), "margin": c.margin, "ci95": c.ci95, "detail": c.detail} for c in claims]
    )


def verdict_table(claims_json: dict[str, list[dict[str, Any]]]) -> pd.DataFrame:
    """All notebooks' claims (the content of claims.json) as one table: notebook, id, claim, held, verdict, margin,
    ci95, detail, why (claim_why where an entry has none)."""
    rows = [
        {"notebook": nb, "id": c.get("id", ""), "claim": c["name"], "held": bool(c["held"]), "verdict": c["verdict"],
         "margin": c["margin"], "ci95": c.get("ci95"), "detail": c.get("detail", ""), "why": c["why"]}
        for nb, claims in sorted(with_why(claims_json).items())
        for c in claims
    ]
    return pd.DataFrame(rows, columns=["notebook", "id", "claim", "held", "verdict", "margin", "ci95", "detail", "why"])


def summary_table(table: pd.DataFrame, not_run: pd.DataFrame | None = None) -> pd.DataFrame:
    """The printable claim table (99_claims_summary): verdict_table's claims, then the claims_not_run ones as 'not run'
    (a claim whose row is not trained is listed, not left out); no `held` column (the verdict says it), the interval as
    '[lo, hi]' with 3 significant digits, numbers in why / detail with at most 4."""
    judged = pd.DataFrame({
        "notebook": table["notebook"], "id": table["id"], "claim": table["claim"], "verdict": table["verdict"],
        "margin": pd.to_numeric(table["margin"], errors="coerce"),
        "ci95": [interval_text(*ci) if isinstance(ci, (list, tuple)) else "" for ci in table["ci95"]],
        "why": table["why"].map(short_numbers), "detail": table["detail"].map(short_numbers)})
    parts = [judged]
    if not_run is not None and len(not_run):
        parts.append(pd.DataFrame({
            "notebook": not_run["notebook"], "id": not_run["id"], "claim": not_run["claim"], "verdict": NOT_RUN,
            "margin": float("nan"), "ci95": "",
            "why": (not_run["why"] if "why" in not_run else pd.Series("", index=not_run.index)).map(short_numbers),
            "detail": ""}))
    out = pd.concat(parts, ignore_index=True) if len(parts) > 1 else judged
    return out.sort_values("notebook", kind="stable").reset_index(drop=True)


# The paper's claims the agent notebooks judge (docs/experiments.md §6): id -> (notebook, claim). A claims.json entry
# answers an id when its own id is the id or starts with "<id>." (S.random.4 answers S.random).
PAPER_CLAIMS: dict[str, tuple[str, str]] = {
    "T1.select": ("01_table1_high_level_actions", "view selection helps: SR and SPL of #1 > #3 and of #2 > #4"),
    "T1.close": ("01_table1_high_level_actions", "knowing navigable directions gets close to the graph: |SR #2 - SR #1| within 5 points"),
    "T1.time": ("01_table1_high_level_actions", "teleportation is faster: Time #1 < #2 and #3 < #4"),
    "T2.select": ("02_table2_fixed_forward_distance", "view selection beats no selection at every forward distance: SR and SPL of #5 > #1, #6 > #2, #7 > #3, #8 > #4"),
    "T2.time": ("02_table2_fixed_forward_distance", "longer forward steps are faster: Time decreases with D in both groups"),
    "T4.graph": ("04_table4_graph_vs_predictor", "graph beats low-level for both agents: SPL #1 > #5, #6 > #10"),
    "T4.transfer": ("04_table4_graph_vs_predictor", "a graph-trained agent loses when run with predicted waypoints: SPL #2 < #1, #7 < #6"),
    "T4.trainpred": ("04_table4_graph_vs_predictor", "training with the predictor beats graph transfer: SPL #3 > #2, #8 > #7"),
    "T4.aug": ("04_table4_graph_vs_predictor", "waypoint augmentation helps: SR and SPL #4 > #3, #9 > #8"),
    "T4.gap": ("04_table4_graph_vs_predictor", "predicted waypoints close the discrete-continuous gap: SPL #4 > #5 and #9 > #10, and VLN-BERT's gain > CMA's"),
    "T4.cma_aug_vs_graph": ("04_table4_graph_vs_predictor", "CMA with augmented waypoints reaches CMA on the graph: SPL #4 >= #1 - 1 point"),
    "T5.sota": ("05_table5_r2r_ce_comparison", "on test, both our agents beat the low-level CMA (VLN-CE row) in SR and SPL"),
    "T5.bert": ("05_table5_r2r_ce_comparison", "on test, VLN-BERT >= CMA in SPL"),
    "T6.sota": ("06_table6_rxr_ce_comparison", "RxR test: both our agents beat the low-level CMA in SR, SPL, nDTW, SDTW"),
    "A1.mp3d": ("tableA1_agents_mp3d_vs_habitat_graphs", "agents on the raw MP3D-like graph reach higher SR than on the constructed graph (seen and unseen)"),
    "A2.slide": ("tableA2_rxr_sliding", "sliding helps RxR agents: SR and SPL with sliding > without, both agents"),
    "S.language": ("04_table4_graph_vs_predictor", "the trained agents beat their no-language variants (SR, predictor-aug)"),
    "S.random": ("04_table4_graph_vs_predictor", "every trained agent beats the random agent of its action space (SR)"),
    "S.oracle": ("04_table4_graph_vs_predictor", "oracle SR >= 95% for every action space on val_unseen"),
}


def claims_not_run(claims_json: dict[str, list[dict[str, Any]]], expected: dict[str, tuple[str, str]] | None = None,
                   notes: dict[str, list[str]] | None = None) -> pd.DataFrame:
    """The expected claims (default PAPER_CLAIMS) that no claims.json entry answers, verdict 'not run'. With `notes`
    (claims_not_run.json: notebook -> '<id> (needs rows ...)'), a `why` column gives the rows each one needs and the
    sub-claims judged without them, and the notebooks' other claims still missing rows (S.random.10 while S.random.1
    answers S.random) are listed too, with the text of the expected claim they belong to."""
    expected = expected if expected is not None else PAPER_CLAIMS
    ids = {str(c.get("id", "")) for cs in claims_json.values() for c in cs}
    belongs = lambda cid, e: cid == e or cid.startswith(e + ".")  # noqa: E731
    answered = lambda cid: any(belongs(i, cid) for i in ids)  # noqa: E731
    parsed = [(nb, m.group(1), m.group(2)) for nb, ns in sorted((notes or {}).items()) for n in ns
              if (m := NOT_RUN_NOTE.match(n))]
    why = lambda cid: "; ".join(w for _, i, w in parsed if belongs(i, cid))  # noqa: E731
    rows = [{"notebook": nb, "id": cid, "claim": text, "verdict": "not run", "why": why(cid)}
            for cid, (nb, text) in expected.items() if not answered(cid)]
    listed = {r["id"] for r in rows}
    for nb, cid, reason in parsed:
        if cid in ids or any(belongs(cid, e) for e in listed):
            continue
        family = max((e for e in expected if belongs(cid, e)), key=len, default="")
        rows.append({"notebook": nb, "id": cid, "claim": expected[family][1] if family else "", "verdict": "not run",
                     "why": reason})
        listed.add(cid)
    columns = ["notebook", "id", "claim", "verdict", *(["why"] if notes is not None else [])]
    return pd.DataFrame(rows, columns=["notebook", "id", "claim", "verdict", "why"])[columns]


def verdict_counts(table: pd.DataFrame, not_run: pd.DataFrame | None = None) -> pd.DataFrame:
    """Claims per verdict (held / not held / inconclusive) per notebook, with a total row; `claims` counts the
    judged ones. With `not_run` (claims_not_run) a 'not run' column counts the expected claims still missing."""
    verdicts = ["held", "not held", "inconclusive"]
    columns = ["notebook", *verdicts, *(["not run"] if not_run is not None else []), "claims"]
    parts = [table[["notebook", "verdict"]]] if not table.empty else []
    if not_run is not None and not not_run.empty:
        parts.append(not_run[["notebook", "verdict"]])
    if not parts:
        return pd.DataFrame(columns=columns)
    both = pd.concat(parts, ignore_index=True)
    counts = pd.crosstab(both["notebook"], both["verdict"].str.lower())
    for v in columns[1:-1]:
        if v not in counts:
            counts[v] = 0
    counts = counts[columns[1:-1]]
    counts.loc["all"] = counts.sum()
    counts["claims"] = counts[verdicts].sum(axis=1)
    return counts.reset_index().rename(columns={"index": "notebook"})[columns]


def table_links(output_dir: str | Path) -> pd.DataFrame:
    """The markdown tables of an output folder, one per line, with the notebook each belongs to (file stem prefix)."""
    paths = sorted(Path(output_dir).glob("*.md"))
    return pd.DataFrame([{"table": p.stem, "file": p.name} for p in paths if not p.stem.startswith("99_")], columns=["table", "file"])


def to_markdown(df: pd.DataFrame, floatfmt: str | Callable[[float], str] = ".2f") -> str:
    """Markdown table of a DataFrame (no extra dependency); floatfmt: a format spec or a function (e.g. short)."""
    cols = [str(c) for c in df.columns]
    idx_name = df.index.name if df.index.name is not None else ""
    show_index = not isinstance(df.index, pd.RangeIndex)
    header = ([str(idx_name)] if show_index else []) + cols

    def fmt(v: Any) -> str:
        if v is pd.NA:
            return ""
        if isinstance(v, (float, np.floating)):
            if np.isnan(v):
                return ""
            return floatfmt(float(v)) if callable(floatfmt) else format(float(v), floatfmt)
        return _cell(str(v))

    header = [_cell(h) for h in header]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for idx, row in df.iterrows():
        cells = ([fmt(idx)] if show_index else []) + [fmt(v) for v in row.tolist()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _cell(text: str) -> str:
    """A markdown table cell's text: '|' escaped (a claim's '|SR #2 - SR #1|' would split the row), newlines as spaces."""
    return text.replace("\\|", "|").replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def write_table(df: pd.DataFrame, output_dir: str | Path, name: str, floatfmt: str | Callable[[float], str] = ".2f"
                ) -> tuple[Path, Path]:
    """Write <output_dir>/<name>.csv and .md atomically; returns both paths."""
    out = Path(output_dir)
    csv_path = atomic_write_text(out / f"{name}.csv", df.to_csv(index=not isinstance(df.index, pd.RangeIndex)))
    md_path = atomic_write_text(out / f"{name}.md", to_markdown(df, floatfmt))
    return csv_path, md_path


def save_figure(fig: Any, output_dir: str | Path, name: str, dpi: int = 120) -> Path:
    """Save a matplotlib figure as <output_dir>/<name>.png atomically."""
    from vlnrepro.io_utils import atomic_write

    path = Path(output_dir) / f"{name}.png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png"))
    return path


def dumps(obj: Any) -> str:
    """Readable JSON of results (for notebook printing)."""
    return json.dumps(_clean(obj), indent=2)
