"""Data flows one way (ARCHITECTURE.md): a lower layer never imports a higher one."""

import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "vlnrepro"
LAYERS = [("config", "io_utils", "metrics", "stats", "code_version", "artifacts", "cpu_kernels"), ("scenes",), ("environment",), ("graphs", "data"), ("encoders",),
          ("predictor",), ("agents",), ("training",), ("experiments",)]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}
IMPORT = re.compile(r"^\s*(?:from|import)\s+vlnrepro\.(\w+)", re.M)


def test_no_module_imports_a_higher_layer():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        top = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        if top not in RANK:
            continue
        for target in IMPORT.findall(path.read_text()):
            if target in RANK and RANK[target] > RANK[top]:
                bad.append(f"{path.relative_to(PACKAGE.parent)} imports vlnrepro.{target}")
    assert not bad, "\n".join(bad)


def test_every_package_module_is_in_a_layer():
    tops = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in PACKAGE.rglob("*.py")}
    assert tops - set(RANK) <= {"__init__", "__main__"}, tops - set(RANK)
