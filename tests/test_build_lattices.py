"""`build-lattices`: the houses dealt to worker processes, each held to one thread, the caller's environment kept."""

import os

import pytest

from vlnrepro.__main__ import main
from vlnrepro.training import cli


def _worker_report(tag: str) -> tuple[str, int, str | None, int]:
    """What a worker sees: its tag, its pid, OMP_NUM_THREADS and torch's thread count."""
    import torch

    return tag, os.getpid(), os.environ.get("OMP_NUM_THREADS"), torch.get_num_threads()


def test_deal_gives_every_house_to_exactly_one_worker() -> None:
    houses = [f"h{i}" for i in range(7)]
    shares = cli.deal(houses, 3)
    assert shares == [["h0", "h3", "h6"], ["h1", "h4"], ["h2", "h5"]]
    assert sorted(h for s in shares for h in s) == houses
    assert cli.deal(houses[:1], 4) == [["h0"]]  # no empty shares
    with pytest.raises(ValueError, match="--workers 0"):
        cli.deal(houses, 0)


def test_workers_are_separate_single_threaded_processes_and_the_environment_is_restored(monkeypatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    reports = cli.run_single_threaded(_worker_report, [("a",), ("b",)])
    assert [r[0] for r in reports] == ["a", "b"]
    assert {r[2] for r in reports} == {"1"} and {r[3] for r in reports} == {1}
    assert all(r[1] != os.getpid() for r in reports)
    assert os.environ["OMP_NUM_THREADS"] == "7" and "MKL_NUM_THREADS" not in os.environ


def test_bad_worker_count_is_refused_before_any_work(tmp_path, capsys) -> None:
    assert main(["build-lattices", "--profile", "smoke", "--workers", "0", "--cache-dir", str(tmp_path / "cache")]) == 2
    assert "--workers 0" in capsys.readouterr().err and not (tmp_path / "cache").exists()
