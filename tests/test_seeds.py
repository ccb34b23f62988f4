"""Seed check (vlnrepro.experiments.seeds): per-seed and pooled differences read from run folders."""

from __future__ import annotations

import pytest

from vlnrepro.experiments.agent_tables import Row
from vlnrepro.experiments.results import Claim
from vlnrepro.experiments.seeds import note_seed_check, pooled, run_seeds, seed_check
from vlnrepro.training.result_files import STAT_KEYS, write_stats

LANG = Row("cma", "cma", "predictor-aug", dataset="rxr")
BLIND = Row("no-language:cma", "cma", "predictor-aug", variant="no-language", dataset="rxr", group="control")
PAIRS = {"S.language.rxr:cma": (LANG, BLIND)}
N = 40


def _write(runs, row: Row, seed: int, successes: list[int], split: str = "val_unseen") -> None:
    """Per-episode stats of N episodes, the first `successes` of them (by count) successful."""
    per = {str(e): {**{k: 0.0 for k in STAT_KEYS}, "success": float(e in successes)} for e in range(N)}
    write_stats(runs / row.run_id(seed), split, per)


def test_run_seeds_match_only_the_row(tmp_path):
    for name in ("rxr-cma-predictor-aug-s0", "rxr-cma-predictor-aug-s3", "rxr-cma-predictor-aug-sliding-s1",
                 "rxr-cma-predictor-aug-no-language-s1"):
        (tmp_path / name).mkdir()
    assert run_seeds(tmp_path, LANG) == [0, 3]
    assert run_seeds(tmp_path, BLIND) == [1]


def test_per_seed_and_pooled_lines(tmp_path):
    _write(tmp_path, LANG, 0, list(range(20)))    # 50 %
    _write(tmp_path, BLIND, 0, list(range(10)))   # 25 %
    _write(tmp_path, LANG, 1, list(range(12)))    # 30 %
    _write(tmp_path, BLIND, 1, list(range(12)))   # 30 %
    _write(tmp_path, LANG, 2, list(range(40)))    # a seed without its blind twin: left out
    (tmp_path / BLIND.run_id(2)).mkdir()
    check = seed_check(tmp_path, PAIRS)
    best = check[check["checkpoint"] == "best"].set_index("seeds")
    assert list(best.index) == ["0", "1", "0,1"]
    assert best.loc["0", "diff"] == pytest.approx(25.0) and best.loc["0", "verdict"] == "held"
    assert best.loc["1", "diff"] == pytest.approx(0.0) and best.loc["1", "verdict"] == "inconclusive"
    assert best.loc["0,1", "diff"] == pytest.approx(12.5)
    assert best.loc["0,1", "winner"] == pytest.approx(40.0) and best.loc["0,1", "loser"] == pytest.approx(27.5)
    assert best.loc["0,1", "ci_lo"] < 12.5 < best.loc["0,1", "ci_hi"]
    assert (check["checkpoint"] == "last").sum() == 0  # no `_last` files written
    line = pooled(check, "S.language.rxr:cma")
    assert line is not None and line["episodes"] == N


def test_last_checkpoint_lines_and_note(tmp_path):
    for k in (0, 1):
        _write(tmp_path, LANG, k, list(range(30)))
        _write(tmp_path, BLIND, k, list(range(5)))
        _write(tmp_path, LANG, k, list(range(20)), "val_unseen_last")
        _write(tmp_path, BLIND, k, [], "val_unseen_last")
    check = seed_check(tmp_path, PAIRS)
    last = check[check["checkpoint"] == "last"].set_index("seeds")
    assert last.loc["0,1", "diff"] == pytest.approx(50.0)
    claim = Claim("lang", False, 0.0, "base", "inconclusive", (-1.0, 1.0), "S.language.rxr:cma")
    other = Claim("x", True, 1.0, "keep", "held", (0.5, 1.5), "S.random.rxr:cma")
    noted, kept = note_seed_check([claim, other], check)
    assert noted.outcome == "inconclusive" and noted.ci95 == (-1.0, 1.0)  # the verdict is the grid run's
    assert noted.detail.startswith("base; seed check (SR, best.pt, seeds 0,1 pooled") and "+62.50" in noted.detail
    assert noted.detail.endswith("the verdict is the grid run's")
    spl = note_seed_check([claim], seed_check(tmp_path, PAIRS, metric="SPL"))[0]
    assert spl.detail.startswith("base; seed check (SPL, best.pt")
    assert kept == other


def test_one_seed_gives_no_pooled_line(tmp_path):
    _write(tmp_path, LANG, 0, [1, 2])
    _write(tmp_path, BLIND, 0, [1])
    check = seed_check(tmp_path, PAIRS)
    assert list(check["seeds"]) == ["0"] and pooled(check, "S.language.rxr:cma") is None
    claim = Claim("lang", False, 0.0, "base", "inconclusive", (-1.0, 1.0), "S.language.rxr:cma")
    assert note_seed_check([claim], check) == [claim]
    assert seed_check(tmp_path / "none", PAIRS).empty


def test_exports_are_read_from_either_record_and_a_mix_is_noted(tmp_path):
    import json

    from vlnrepro.training.cli import PROVENANCE

    for k in (0, 1):
        _write(tmp_path, LANG, k, list(range(20)))
        _write(tmp_path, BLIND, k, list(range(10)))
    (tmp_path / LANG.run_id(0) / "evaluations.json").write_text(json.dumps({"val_unseen": {"predictor_weights": "aaaa"}}))
    (tmp_path / BLIND.run_id(0) / "evaluations.json").write_text(json.dumps({"val_unseen": {"predictor_weights": "aaaa"}}))
    (tmp_path / LANG.run_id(1) / PROVENANCE).write_text(json.dumps({"val_unseen": {"predictor_weights": "aaaa"}}))
    check = seed_check(tmp_path, PAIRS).set_index("seeds")
    assert check.loc["0", "exports"] == "aaaa" and check.loc["1", "exports"] == "aaaa, not recorded"
    claim = Claim("lang", False, 0.0, "base", "inconclusive", (-1.0, 1.0), "S.language.rxr:cma")
    assert "predictor exports of its evaluations: aaaa, some not recorded" in note_seed_check([claim], check.reset_index())[0].detail
    (tmp_path / BLIND.run_id(1) / PROVENANCE).write_text(json.dumps({"val_unseen": {"predictor_weights": "aaaa"}}))
    noted = note_seed_check([claim], seed_check(tmp_path, PAIRS))[0]
    assert "predictor exports" not in noted.detail  # one export for every pooled evaluation: nothing to say
    (tmp_path / BLIND.run_id(1) / PROVENANCE).write_text(json.dumps({"val_unseen": {"predictor_weights": "bbbb"}}))
    assert "exports of its evaluations: aaaa, bbbb" in note_seed_check([claim], seed_check(tmp_path, PAIRS))[0].detail


def test_unknown_metric(tmp_path):
    with pytest.raises(KeyError, match="unknown metric"):
        seed_check(tmp_path, PAIRS, metric="XX")
