"""The command line's exit codes: 1 for bad data (DataError names the file and field), 2 for bad arguments."""

from __future__ import annotations

import pytest

from vlnrepro import __main__ as cli
from vlnrepro.io_utils import DataError
from vlnrepro.training import cli as training_cli

COMMANDS = {  # sub-command -> (argv, the vlnrepro.training.cli function it calls)
    "train": (["train", "--profile", "smoke", "--agent", "cma", "--actions", "graph"], "train_command"),
    "inference": (["inference", "--profile", "smoke", "--run", "r2r-cma-graph-s0", "--out", "x.json"], "inference_command"),
    "build-lattices": (["build-lattices", "--profile", "smoke"], "build_lattices_command"),
    "evaluate": (["evaluate", "--profile", "smoke", "--split", "val_unseen", "--run", "r2r-cma-graph-s0"], "evaluate_benchmark"),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_data_exits_1_and_names_file_and_field(command: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """A DataError (a ValueError subclass) is bad data, exit 1, not a bad argument; the message keeps file + field."""
    argv, function = COMMANDS[command]

    def bad_data(*_args: object, **_kwargs: object) -> None:
        raise DataError("runs/x/result.json", "complete", "expected a boolean")

    monkeypatch.setattr(training_cli, function, bad_data)
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert f"vlnrepro {command}: error:" in err and "runs/x/result.json" in err and "'complete'" in err


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_argument_exits_2(command: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """A plain ValueError (an unknown action space, agent, split...) is a bad argument: exit 2."""
    argv, function = COMMANDS[command]

    def bad_argument(*_args: object, **_kwargs: object) -> None:
        raise ValueError("action space 'nope': expected one of ...")

    monkeypatch.setattr(training_cli, function, bad_argument)
    assert cli.main(argv) == 2
    assert f"vlnrepro {command}: error: action space 'nope'" in capsys.readouterr().err


def test_missing_file_exits_1(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """A missing input file is bad data too."""
    def missing(*_args: object, **_kwargs: object) -> None:
        raise FileNotFoundError("results/smoke/runs/r2r-cma-graph-s0/best.pt")

    monkeypatch.setattr(training_cli, "inference_command", missing)
    assert cli.main(COMMANDS["inference"][0]) == 1
    assert "best.pt" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [(["--activation-memory", "2"], "needs --offload-activations"),
                                             (["--offload-activations", "act", "--activation-memory", "-1"], "must be >= 0")])
def test_activation_memory_is_checked_before_anything_runs(extra: list[str], message: str, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture) -> None:
    """train's --activation-memory: a size without --offload-activations, or a negative one, is a bad argument (exit 2)."""
    from vlnrepro.training import distributed

    monkeypatch.setattr(distributed, "init_from_env", lambda: pytest.fail("the process group started before the check"))
    assert cli.main(COMMANDS["train"][0] + extra) == 2
    assert message in capsys.readouterr().err


def test_activation_budget_default_and_size() -> None:
    import argparse

    assert training_cli.activation_budget(argparse.Namespace(offload_activations="d", activation_memory=None)) == 4 * 2**30
    assert training_cli.activation_budget(argparse.Namespace(offload_activations="d", activation_memory=0.5)) == 2**29
    assert training_cli.activation_budget(argparse.Namespace(offload_activations=None, activation_memory=None)) == 4 * 2**30
