"""Cache keys carry the version of the code behind them: a source change invalidates exactly what depends on it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from vlnrepro.code_version import PACKAGE_ROOT, code_version, module_closure
from vlnrepro.experiments import RunCache
from vlnrepro.experiments.table3_jobs import DATA_CODE, TRAIN_CODE


@pytest.fixture()
def tree(tmp_path: Path) -> Path:
    """A copy of the vlnrepro sources to edit."""
    root = tmp_path / "vlnrepro"
    shutil.copytree(PACKAGE_ROOT, root, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "configs"))
    return root


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


def test_closure_follows_imports_and_stays_inside_the_package() -> None:
    closure = module_closure("vlnrepro.predictor.train")
    assert "vlnrepro.predictor.models" in closure and "vlnrepro.predictor.nms" in closure
    assert not any(m.startswith("vlnrepro.experiments") for m in closure)
    assert "vlnrepro.scenes.house" in module_closure("vlnrepro.graphs.benchmark")
    with pytest.raises(ValueError, match="not a module"):
        module_closure("vlnrepro.no_such_module")


def test_changing_a_source_invalidates_what_depends_on_it_and_nothing_else(tree: Path, tmp_path: Path) -> None:
    train0, data0, graphs0 = (code_version(*TRAIN_CODE, root=tree), code_version(*DATA_CODE, root=tree),
                              code_version("vlnrepro.graphs.benchmark", root=tree))
    assert train0 == code_version(*TRAIN_CODE) and data0 == code_version(*DATA_CODE)  # a copy is the same code

    _append(tree / "predictor" / "train.py", "\n# a comment\n")
    assert code_version(*TRAIN_CODE, root=tree) == train0  # comments do not count
    _append(tree / "predictor" / "train.py", "\n\ndef _extra() -> int:\n    \"\"\"A docstring.\"\"\"\n    return 1\n")
    train1 = code_version(*TRAIN_CODE, root=tree)
    assert train1 != train0 and code_version(*DATA_CODE, root=tree) == data0

    _append(tree / "predictor" / "models.py", "\nSCALE = 2\n")  # imported by train.py, not by the data builder
    assert code_version(*TRAIN_CODE, root=tree) != train1 and code_version(*DATA_CODE, root=tree) == data0

    _append(tree / "environment" / "navmesh.py", "\nEPS = 1e-9\n")  # used by targets / data and by the graphs
    assert code_version(*DATA_CODE, root=tree) != data0
    assert code_version("vlnrepro.graphs.benchmark", root=tree) != graphs0

    # a cache entry keyed with the old code version is not found under the new one
    cache = RunCache(tmp_path / "runs")
    old = {"what": "table3/predictor_run", "code": train0}
    cache.get_or_run(old, lambda d: {"ok": 1})
    assert cache.has(old) and not cache.has({**old, "code": code_version(*TRAIN_CODE, root=tree)})


def test_run_cache_logs_reuse(tmp_path: Path) -> None:
    from vlnrepro.io_utils import read_cache_usage

    cache = RunCache(tmp_path / "runs")
    spec = {"what": "demo", "x": 1}
    cache.get_or_run(spec, lambda d: {"v": 1})
    cache.get_or_run(spec, lambda d: {"v": 2})
    log = read_cache_usage(tmp_path)
    assert [(r["what"], r["reused"]) for r in log] == [("demo", False), ("demo", True)]
    assert log[0]["key"] == RunCache.key(spec)
