"""The scorecard and the claim tables: why beside each claim, verdict spellings, numbers short, rows not run listed."""

import re
from pathlib import Path

import pandas as pd
import pytest

from vlnrepro.experiments.claims import all_of, bootstrap_claim, greater
from vlnrepro.experiments.results import (Claim, claim_why, claims_not_run, load_results, record_claims, summary_table,
                                          to_markdown, verdict_table, with_why)
from vlnrepro.experiments.scorecard import HEADLINES, headline_table, scorecard, write_scorecard
from vlnrepro.io_utils import atomic_write_json
from vlnrepro.stats import Interval

ROOT = Path(__file__).resolve().parents[1]
FULL = ROOT / "results" / "full"
TOKEN = re.compile(r"(?<![\w.])[+-]?\d+(?:\.\d+)?(?!\w)")  # numbers as a reader sees them (not inside words or digests)
VERDICTS = ("held", "not held", "inconclusive", "not run")


def _sig(token: str) -> int:
    """Significant digits a written number shows (trailing zeros of a whole number do not count)."""
    body = token.lstrip("+-")
    digits = body.replace(".", "").lstrip("0")
    return len(digits if "." in body else digits.rstrip("0")) or 1


def _long_numbers(text: str) -> list[str]:
    return [t for t in TOKEN.findall(text) if _sig(t) > 4]


def _iv(est, lo, hi):
    return Interval(est, lo, hi, 600, 10_000)


def _claims() -> list[Claim]:
    """A held, a not-held and an inconclusive composite claim, with long floats as the bootstrap gives them."""
    held = all_of("T4.aug: waypoint augmentation helps", [bootstrap_claim("SR #4 > #3", _iv(20.333333333, 15.33333333, 25.3333333)),
                                                          bootstrap_claim("SPL #4 > #3", _iv(15.906934765, 11.334858500, 20.40283492))], id="T4.aug")
    not_held = all_of("T4.trainpred: training with the predictor beats graph transfer",
                      [bootstrap_claim("SPL #3 > #2", _iv(-1.7271928, -5.97048, 2.667183)),
                       bootstrap_claim("SPL #8 > #7", _iv(-10.839589776620295, -14.96087445391364, -6.643422593037711))],
                      id="T4.trainpred")
    unsure = all_of("T4.transfer: a graph-trained agent loses", [bootstrap_claim("SPL #1 > #2", _iv(0.6451, -3.19012345, 4.3981234))],
                    id="T4.transfer")
    return [held, not_held, unsure]


def _profile(tmp_path: Path) -> Path:
    """A results folder: Table 4's claims (one claim not run: row 10), a legacy A2 entry, Table 4 beside the paper
    without row 10."""
    out = tmp_path / "results"
    record_claims(out, "04_table4_graph_vs_predictor", _claims(),
                  ["T4.graph (needs rows 10; judged without them: SPL #1 > #5: held (+12.549 [+8.683, +16.423]))"])
    legacy = {"name": "train kept fraction matches the paper's", "held": False, "margin": -0.0960920602643497, "ci95": None,
              "verdict": "NOT held", "id": "adjust.kept.train",
              "detail": "9499/10819 kept (0.878) vs paper 10755/10819 (0.994); our train reference is the densified path"}
    claims = load_results(out)
    atomic_write_json(out / "claims.json", {**claims, "A2_trajectory_adjustment": [legacy]})
    rows = [{"row": str(r), "agent": "CMA" if r < 6 else "VLN-BERT", "unseen_SR": 30.123456789 + r, "unseen_SR_paper": 30.0,
             "unseen_SPL": 25.98765432 + r, "unseen_SPL_paper": 25.0} for r in range(1, 10)]
    pd.DataFrame(rows).to_csv(out / "04_table4_graph_vs_predictor_vs_paper.csv", index=False)
    return out


def _claim_lines(text: str) -> dict[str, list[str]]:
    """Markdown claim-table rows by claim id: their cells."""
    out = {}
    for line in text.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) >= 6 and cells[0] not in ("id", "---") and cells[2] in VERDICTS:
            out[cells[0]] = cells
    return out


def test_claim_why_names_the_failing_part_against_zero_and_is_empty_when_held():
    held, not_held, unsure = _claims()
    assert claim_why(held.record()) == "" and held.record()["why"] == ""
    why = not_held.record()["why"]
    assert why.startswith("SPL #8 > #7: not held (margin -10.8, 95% interval [-15.0, -6.64] below 0)")  # not held first
    assert "SPL #3 > #2: inconclusive" in why and "contains 0" in why and "SPL #4" not in why
    assert "contains 0" in unsure.record()["why"]
    point = greater("nodes grow", 10, 12)
    assert point.verdict() == "not held" and point.record()["verdict"] == "not held"  # one spelling, no 'NOT held'
    assert point.record()["why"] == "margin -2.00 not above 0: 10.0 vs 12.0"  # the detail's 10.000 shortened
    assert Claim("x", False, float("nan"), "could not be evaluated: KeyError: 'row'").record()["why"].startswith("could not")


def test_with_why_completes_entries_written_before_it(tmp_path):
    claims = with_why(load_results(_profile(tmp_path)))
    legacy = claims["A2_trajectory_adjustment"][0]
    assert legacy["verdict"] == "not held"
    assert legacy["why"].startswith("margin -0.0961 not above 0: 9499/10.82k kept (0.878)")
    assert "our train reference" in legacy["why"] and not _long_numbers(legacy["why"])
    recorded = claims["04_table4_graph_vs_predictor"]
    assert [c["why"] for c in recorded] == [c.record()["why"] for c in _claims()]  # the judging code's why, kept
    assert {"id", "verdict", "ci95", "held", "margin", "detail", "name", "why"} <= set(recorded[0])


def test_summary_table_has_no_held_column_short_numbers_and_the_claims_not_run(tmp_path):
    out = _profile(tmp_path)
    claims = load_results(out)
    table = verdict_table(claims)
    assert "held" in table  # the DataFrame keeps it (API); the printed table does not
    summary = summary_table(table, claims_not_run(claims, notes=load_results(out, "claims_not_run.json")))
    assert "held" not in summary.columns
    assert set(summary["verdict"]) <= set(VERDICTS) and "NOT held" not in set(summary["verdict"])
    md = to_markdown(summary, floatfmt=lambda v: f"{v:+.3g}")
    assert "[+15.3, +25.3]" in md and "0.4534" not in md
    assert not _long_numbers(md), _long_numbers(md)
    not_run = summary[summary["id"] == "T4.graph"]
    assert not_run["verdict"].tolist() == ["not run"] and "needs rows 10" in not_run["why"].iloc[0]


def test_scorecard_lists_every_claim_with_verdict_why_and_the_rows_not_run(tmp_path):
    out = _profile(tmp_path)
    path = write_scorecard(out, "synthetic")
    text = path.read_text()
    assert path.name == "scorecard.md" and "**margin**" in text
    assert not _long_numbers(text), _long_numbers(text)
    lines = _claim_lines(text)
    assert lines["T4.aug"][2] == "held" and lines["T4.aug"][5] == ""
    assert lines["T4.trainpred"][2] == "not held" and lines["T4.trainpred"][4] == "[-15.0, -6.64]"
    assert "below 0" in lines["T4.trainpred"][5]
    assert lines["T4.transfer"][2] == "inconclusive" and "contains 0" in lines["T4.transfer"][5]
    assert lines["T4.graph"][2] == "not run" and "needs rows 10" in lines["T4.graph"][5]
    assert lines["adjust.kept.train"][2] == "not held" and lines["adjust.kept.train"][5]
    row10 = next(line for line in text.splitlines() if line.startswith("| #10 "))
    assert row10.count("not run") == 2  # SR and SPL of the row never trained
    assert "| #1 CMA graph -> graph | 31.1 | 39.3 | -8.20 |" in text  # ours beside the paper's (its file), 3 digits
    for h in HEADLINES:  # every table has its section, its rows not run when its vs_paper table is absent
        assert f"## {h.title} ({h.notebook})" in text


def test_headline_table_matches_the_paper_rows_and_marks_missing_ones(tmp_path):
    out = _profile(tmp_path)
    t4 = headline_table(next(h for h in HEADLINES if h.title == "Table 4"), out)
    assert t4["row"].str.startswith("#").all() and len(t4) == 10
    assert t4["run"].tolist() == [True] * 9 + [False]
    assert t4.loc[0, "SR Δ"] == pytest.approx(31.123456789 - 39.32)
    t6 = headline_table(next(h for h in HEADLINES if h.title == "Table 6"), out)
    assert list(t6["row"]) == ["VLN-CE", "Ours (CMA)", "Ours (VLN-BERT)"] and not t6["run"].any()


@pytest.mark.skipif(not (FULL / "claims.json").exists(), reason="no committed full-profile results")
def test_committed_full_scorecard_lists_every_claim_with_its_verdict():
    claims = load_results(FULL)
    notes = load_results(FULL, "claims_not_run.json")
    ids = {c["id"] for cs in claims.values() for c in cs}
    not_run = set(claims_not_run(claims, notes=notes)["id"])
    for text in [scorecard(FULL, "full")] + ([(FULL / "scorecard.md").read_text()] if (FULL / "scorecard.md").exists() else []):
        lines = _claim_lines(text)
        assert ids | not_run <= set(lines), (ids | not_run) - set(lines)
        assert all(lines[i][2] == "not run" for i in not_run)
        verdicts = {c["id"]: with_why({"x": [c]})["x"][0]["verdict"] for cs in claims.values() for c in cs}
        assert all(lines[i][2] == v for i, v in verdicts.items())
        assert all(lines[i][5] for i, v in verdicts.items() if v != "held")  # a reason beside every claim not held
        assert not _long_numbers(text), _long_numbers(text)[:10]
