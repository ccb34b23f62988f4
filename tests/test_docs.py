"""The documents agree with the committed results and with the repository (issue 52).

- Claim ids quoted in README.md / REPRODUCE.md with a verdict word or a margin and interval match
  results/full/claims.json (claims_not_run.json for the claims not run); the claim counts and README's headline
  numbers match claims.json and the `*_vs_paper.csv` tables.
- Size and shape: README <= 150 lines, REPRODUCE <= 500, no non-table line over 200 characters in README, REPRODUCE
  and ARCHITECTURE, no dated heading in REPRODUCE.
- Every `*.md` document the library and the documents name exists; every `docs/... §N` they cite is a section; the
  design files outside the repository are not cited (only the data root ../shared/data is).
- CITATION.cff parses and names the paper as its preferred citation.
"""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "full"
CLAIM_DOCS = ("README.md", "REPRODUCE.md")
WIDTH_DOCS = ("README.md", "REPRODUCE.md", "ARCHITECTURE.md")
MAX_LINES = {"README.md": 150, "REPRODUCE.md": 500}
MAX_WIDTH = 200
SCORECARD = "results/full/scorecard.md"

# A claim id: a known family prefix, a dot, then id characters; a trailing '.' / ':' is punctuation, not the id.
ID_TOKEN = re.compile(r"(?<![\w/.-])(?:T[1-6]|S|A[12]|G|adjust)\.[A-Za-z0-9_.:*-]*[A-Za-z0-9_*]")
VERDICT = re.compile(r"\b(not held|not run|held|inconclusive)\b", re.IGNORECASE)
NUMBER = r"[+-]?\d+(?:\.\d+)?"
# right after a verdict word (or right after the id): 'margin [lo, hi]', e.g. 'held (+3.9 [+0.5, +7.5])' or a table row
MARGIN_CI = re.compile(rf"^[\s(|:,]*(?:margin\s*)?(?P<m>{NUMBER})\s*\[\s*(?P<lo>{NUMBER})\s*,\s*(?P<hi>{NUMBER})\s*\]")
COUNTS = re.compile(r"(\d+) claims (?:are )?judged: (\d+) held, (\d+) not held, (\d+) inconclusive(?:; (\d+) not run)?")
DATE = re.compile(r"\b\d{4}-\d{2}-\d{2}\b")
MD_NAME = re.compile(r"[A-Za-z0-9_./<>{}*-]*[A-Za-z0-9_>}*]\.md\b")
SECTION_CITE = re.compile(r"docs/(experiments|design)\.md`?\s*§\s*(\d+)(?:\s*[-–]\s*(\d+))?")
# the design files that lived outside the repository (built up so this file does not cite them itself)
OUTSIDE_DOCS = re.compile(r"\b(?:EXPERIMENTS|SPEC)(?:\.md\b|\s*§\s*\d|\s+\d)|\.\./shared/(?!data\b)")
TABLE_STEMS = {"1": "01_table1_high_level_actions", "2": "02_table2_fixed_forward_distance",
               "3": "03_table3_waypoint_predictors", "4": "04_table4_graph_vs_predictor",
               "5": "05_table5_r2r_ce_comparison", "6": "06_table6_rxr_ce_comparison",
               "A1": "tableA1_agents_mp3d_vs_habitat_graphs", "A2": "tableA2_rxr_sliding"}


def _read(name: str) -> str:
    return (ROOT / name).read_text(encoding="utf-8")


def _judged() -> dict[str, dict]:
    """claims.json entries by id."""
    claims = json.loads((RESULTS / "claims.json").read_text(encoding="utf-8"))
    return {c["id"]: c for entries in claims.values() for c in entries if c.get("id")}


def _not_run() -> set[str]:
    """Ids of the claims not run ('<id> (needs rows ...)' notes of claims_not_run.json)."""
    notes = json.loads((RESULTS / "claims_not_run.json").read_text(encoding="utf-8"))
    return {note.split()[0] for entries in notes.values() for note in entries}


def _prose_lines(text: str) -> list[tuple[int, str, bool]]:
    """(line number, line, inside a code fence) for every line."""
    out, fenced = [], False
    for i, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            out.append((i, line, True))
            continue
        out.append((i, line, fenced))
    return out


def _close(written: str, actual: float) -> bool:
    """`written` is `actual` rounded to the decimals it shows."""
    decimals = len(written.split(".")[1]) if "." in written else 0
    return abs(float(written) - actual) <= 0.5 * 10 ** -decimals + 1e-9


def claim_mismatches(text: str, judged: dict[str, dict], not_run: set[str], doc: str = "doc") -> list[str]:
    """Every place where `text` quotes a claim's verdict, margin or interval differently from the results."""
    known = set(judged) | not_run
    errors = []
    for n, line, _ in _prose_lines(text):
        hits = [m for m in ID_TOKEN.finditer(line)]
        for m in hits:
            cid = m.group(0)
            if cid not in known and not cid.endswith("*") and not any(k.startswith((cid + ".", cid + ":")) for k in known):
                errors.append(f"{doc}:{n}: {cid} is no claim id of claims.json / claims_not_run.json (nor a family of them)")
        ids = [m for m in hits if m.group(0) in known]
        for k, m in enumerate(ids):
            cid = m.group(0)
            segment = line[m.end():ids[k + 1].start() if k + 1 < len(ids) else len(line)]
            want = "not run" if cid in not_run else judged[cid]["verdict"].lower()
            verdict = VERDICT.search(segment)
            rest = segment
            if verdict is not None:
                if verdict.group(1).lower() != want:
                    errors.append(f"{doc}:{n}: {cid} is quoted as {verdict.group(1)!r}, the results say {want!r}")
                rest = segment[verdict.end():]
            numbers = MARGIN_CI.match(rest)
            if numbers is None:
                continue
            if cid in not_run:
                errors.append(f"{doc}:{n}: {cid} is not run but is quoted with a margin")
                continue
            c = judged[cid]
            if not _close(numbers["m"], c["margin"]):
                errors.append(f"{doc}:{n}: {cid} margin {numbers['m']} != {c['margin']:.3f}")
            if c.get("ci95") is None or not (_close(numbers["lo"], c["ci95"][0]) and _close(numbers["hi"], c["ci95"][1])):
                errors.append(f"{doc}:{n}: {cid} interval [{numbers['lo']}, {numbers['hi']}] != {c.get('ci95')}")
    return errors


def test_claims_quoted_in_readme_and_reproduce_match_the_results() -> None:
    judged, not_run = _judged(), _not_run()
    quoted, errors = 0, []
    for doc in CLAIM_DOCS:
        text = _read(doc)
        quoted += len([m for m in ID_TOKEN.finditer(text) if m.group(0) in judged or m.group(0) in not_run])
        errors += claim_mismatches(text, judged, not_run, doc)
    assert quoted >= 20, "README / REPRODUCE should quote the paper's claims"
    assert not errors, "\n".join(errors)


def test_the_claim_check_catches_a_wrong_verdict_margin_interval_and_id() -> None:
    judged = {"T6.x": {"verdict": "not held", "margin": -5.666, "ci95": [-10.166, -1.166]}}
    assert not claim_mismatches("| 1 | T6.x | close | not held | -5.7 [-10.2, -1.2] |", judged, set())
    assert claim_mismatches("T6.x held", judged, set())  # "held" is not "not held"
    assert claim_mismatches("T6.x not held (-11.5 [-16.2, -6.8])", judged, set())
    assert claim_mismatches("T6.x not held (-5.7 [-10.2, -6.8])", judged, set())
    assert claim_mismatches("T6.y held", judged, set())  # an id that does not exist
    assert claim_mismatches("T6.z held", judged, {"T6.z"})  # a not-run claim quoted with a verdict
    assert not claim_mismatches("T6.z not run; T6.x not held, its other part held", judged, {"T6.z"})


def test_claim_counts_match_claims_json() -> None:
    judged, not_run = _judged(), _not_run()
    verdicts = [c["verdict"].lower() for c in judged.values()]
    want = (len(verdicts), verdicts.count("held"), verdicts.count("not held"), verdicts.count("inconclusive"), len(not_run))
    found = 0
    for doc in CLAIM_DOCS:
        for m in COUNTS.finditer(_read(doc)):
            found += 1
            got = tuple(int(g) if g is not None else None for g in m.groups())
            assert got[:4] == want[:4] and got[4] in (None, want[4]), f"{doc}: {m.group(0)!r}, claims.json: {want}"
    assert found >= 1, "README should state how many claims are judged"


def _table_rows(text: str, header: list[str]) -> list[list[str]]:
    """The rows of the markdown table whose header is exactly `header`."""
    rows, inside = [], False
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("|") else None
        if cells == header:
            inside = True
        elif cells is None:
            inside = False
        elif inside and not set("".join(cells)) <= set("-: "):
            rows.append(cells)
    return rows


def test_readme_headline_numbers_match_the_vs_paper_tables() -> None:
    rows = _table_rows(_read("README.md"), ["table", "row", "column", "ours", "paper", "Δ"])
    assert len(rows) >= 8, "README should show the headline numbers of every paper table"
    for table, row, column, ours, paper, delta in rows:
        stem = TABLE_STEMS[table]
        with open(RESULTS / f"{stem}_vs_paper.csv", encoding="utf-8") as f:
            records = list(csv.DictReader(f))
        key = row.split()[0].split("/")
        match = [r for r in records if (r["row"] == key[0] if "row" in r else list(r.values())[:len(key)] == key)]
        assert len(match) == 1, f"README headline row {table} {row}: {len(match)} rows of {stem}_vs_paper.csv match"
        rec = match[0]
        o, p = (float(rec[column]), float(rec[f"{column}_paper"])) if f"{column}_paper" in rec else \
            (float(rec[f"{column} ours"]), float(rec[f"{column} paper"]))
        assert _close(ours, o) and _close(paper, p) and _close(delta, o - p), \
            f"README headline {table} {row} {column}: {ours} / {paper} / {delta}, the CSV has {o} / {p} / {o - p}"


def test_length_width_and_undated_headings() -> None:
    errors = []
    for doc, limit in MAX_LINES.items():
        n = len(_read(doc).splitlines())
        if n > limit:
            errors.append(f"{doc}: {n} lines > {limit}")
    for doc in WIDTH_DOCS:
        for n, line, _ in _prose_lines(_read(doc)):
            if len(line) > MAX_WIDTH and not line.lstrip().startswith("|"):
                errors.append(f"{doc}:{n}: {len(line)} characters")
    for n, line, fenced in _prose_lines(_read("REPRODUCE.md")):
        if not fenced and line.startswith("#") and DATE.search(line):
            errors.append(f"REPRODUCE.md:{n}: dated heading {line!r}")
    assert not errors, "\n".join(errors)


def _repo_files() -> list[Path]:
    """The repository's files (the virtual environment, git's store and the caches left out)."""
    skip = {".git", ".venv", "cache", "__pycache__", ".pytest_cache", ".hypothesis", "smoke"}
    out = []
    for folder, dirs, files in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in skip]
        out += [Path(folder) / f for f in files]
    return out


def _doc_sources() -> list[Path]:
    """README, REPRODUCE, ARCHITECTURE, docs/*.md and the library's sources."""
    return [*(ROOT / d for d in WIDTH_DOCS), *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "vlnrepro").rglob("*.py"))]


def test_every_markdown_document_named_exists() -> None:
    names = {p.name.lower() for p in _repo_files() if p.suffix == ".md"}
    missing = set()
    for src in _doc_sources():
        for m in MD_NAME.finditer(src.read_text(encoding="utf-8")):
            name = m.group(0).lstrip("./")
            if any(ch in name for ch in "<>{}*") or not name:
                continue  # a pattern such as <table>.md, not a file
            if (ROOT / name).is_file() or (src.parent / m.group(0)).is_file():
                continue
            if "/" not in name and name.lower() in names:
                continue  # a bare name resolves to the repository file of that name
            missing.add(f"{name} (named in {src.relative_to(ROOT)})")
    assert not missing, "named but absent:\n" + "\n".join(sorted(missing))


def _section_numbers(doc: str) -> set[int]:
    return {int(m.group(1)) for m in re.finditer(r"^## (\d+)\. ", _read(doc), re.MULTILINE)}


def test_design_sections_cited_exist() -> None:
    sections = {"experiments": _section_numbers("docs/experiments.md"), "design": _section_numbers("docs/design.md")}
    assert sections["experiments"] == set(range(1, 8)) and sections["design"] == set(range(1, 10))
    sources = [*_doc_sources(), *(ROOT / "notebooks").glob("*.ipynb"), *(ROOT / "tests").glob("*.py"),
               *(ROOT / "diagnostics").glob("*.py"), *(ROOT / "benchmarks").glob("*.py"), ROOT / "REPRODUCE.md"]
    cited, errors = 0, []
    for src in sources:
        for m in SECTION_CITE.finditer(src.read_text(encoding="utf-8")):
            first, last = int(m.group(2)), int(m.group(3) or m.group(2))
            cited += 1
            for k in range(first, last + 1):
                if k not in sections[m.group(1)]:
                    errors.append(f"{src.relative_to(ROOT)}: {m.group(0)!r}: no section {k}")
    assert cited >= 5 and not errors, "\n".join(errors)


def test_paper_claim_ids_defined_in_docs_are_the_results_ids() -> None:
    table = _table_rows(_read("docs/experiments.md"), ["id", "table", "claim"])
    ids = {row[0] for row in table}
    families = {"S.language", "S.random", "S.oracle"}
    assert families <= ids
    known = set(_judged()) | _not_run()
    assert ids - families <= known, sorted(ids - families - known)
    assert {k for k in known if re.match(r"^(T[1-6]|A[12])\.", k) and not k.startswith("T3.")} <= ids


def _texts_outside_the_library() -> dict[str, str]:
    """README, REPRODUCE, ARCHITECTURE, docs, notebooks (every cell), tests, diagnostics, benchmarks."""
    out = {d: _read(d) for d in WIDTH_DOCS}
    out.update({str(p.relative_to(ROOT)): p.read_text(encoding="utf-8") for p in sorted((ROOT / "docs").glob("*.md"))})
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb.read_text(encoding="utf-8"))["cells"]
        out[str(nb.relative_to(ROOT))] = "\n".join("".join(c["source"]) for c in cells)
    for folder in ("tests", "diagnostics", "benchmarks"):
        out.update({str(p.relative_to(ROOT)): p.read_text(encoding="utf-8") for p in sorted((ROOT / folder).glob("*.py"))})
    return out


def _outside_citations(texts: dict[str, str]) -> list[str]:
    return [f"{name}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)!r}"
            for name, text in texts.items() for m in OUTSIDE_DOCS.finditer(text)]


def test_no_document_outside_the_repository_is_cited() -> None:
    assert _outside_citations({"t": "see SP" + "EC §8 and ../sha" + "red/paper/x, EXPERI" + "MENTS.md §5"}) != []
    assert _outside_citations({"t": "data at ../shared/data; SPEC = RunSpec(...)"}) == []
    hits = _outside_citations(_texts_outside_the_library())
    assert not hits, "\n".join(hits)


def test_the_library_cites_the_docs_by_their_repository_paths() -> None:
    texts = {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8") for p in sorted((ROOT / "vlnrepro").rglob("*.py"))}
    hits = _outside_citations(texts)
    assert not hits, "\n".join(hits)


def test_citation_cff_prefers_the_paper() -> None:
    cff = yaml.safe_load(_read("CITATION.cff"))
    assert cff["cff-version"].startswith("1.2")
    paper = cff["preferred-citation"]
    assert paper["title"] == ("Bridging the Gap Between Learning in Discrete and Continuous Environments for "
                              "Vision-and-Language Navigation")
    assert [(a["given-names"], a["family-names"]) for a in paper["authors"]] == [
        ("Yicong", "Hong"), ("Zun", "Wang"), ("Qi", "Wu"), ("Stephen", "Gould")]
    assert paper["year"] == 2022 and "CVPR" in paper["collection-title"]
