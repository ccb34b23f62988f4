"""Notebooks see the same folders from the repo root (papermill) and from notebooks/ (Jupyter opened interactively)."""

import json
import os
import time
from pathlib import Path

import nbformat
import pytest

from vlnrepro.experiments import find_repo_root, load_results, paths, regenerate, resolve_notebook_paths

ROOT = find_repo_root()
NOTEBOOKS = ROOT / "notebooks"
SMOKE = ROOT / "results" / "smoke"
A1 = "A1_graph_statistics"
SKIP_NOTE = "real graphs not found"
TCP_WARNING = "without encryption"


def _tree(folder: Path, prune: tuple[Path, ...] = ()) -> list[Path]:
    """Files under folder, not descending into .venv / .git or the pruned folders."""
    found = []
    for base, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if d not in (".venv", ".git") and Path(base, d) not in prune]
        found += [Path(base, f) for f in files]
    return found


def test_relative_paths_from_notebooks_dir_point_into_the_repo(monkeypatch):
    monkeypatch.chdir(NOTEBOOKS)
    data_root, output_dir = resolve_notebook_paths("../shared/data", "results/smoke")
    assert (data_root, output_dir) == ("../../shared/data", "../results/smoke")
    assert Path(os.path.abspath(data_root)) == Path(os.path.normpath(ROOT / "../shared/data"))
    assert Path(os.path.abspath(output_dir)) == SMOKE


def test_paths_unchanged_from_repo_root(monkeypatch):
    monkeypatch.chdir(ROOT)
    assert resolve_notebook_paths("../shared/data", "results/smoke") == ("../shared/data", "results/smoke")


def test_absolute_paths_left_alone_and_any_cwd_works(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_notebook_paths(str(tmp_path / "data"), "/somewhere/out") == (str(tmp_path / "data"), "/somewhere/out")
    _, output_dir = resolve_notebook_paths(tmp_path, "results/smoke")
    assert Path(os.path.abspath(output_dir)) == SMOKE


def test_repo_root_falls_back_to_cwd_then_fails_clearly(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "__file__", str(tmp_path / "site-packages" / "vlnrepro" / "experiments" / "paths.py"))
    assert paths.find_repo_root(NOTEBOOKS) == ROOT  # package installed elsewhere: found above the cwd
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "other"\n')  # another project's root is not ours
    with pytest.raises(FileNotFoundError, match="repository root not found"):
        paths.find_repo_root(tmp_path)


def test_every_notebook_resolves_its_paths_right_after_the_parameters_cell():
    for book in sorted(NOTEBOOKS.glob("*.ipynb")):
        cells = [c for c in nbformat.read(book, as_version=4).cells if c.cell_type == "code"]
        first = next(i for i, c in enumerate(cells) if "parameters" in c.metadata.get("tags", []))
        assert "data_root, output_dir = resolve_notebook_paths(data_root, output_dir)" in cells[first + 1].source, book.name


def test_regeneration_kernel_is_quiet(tmp_path, capfd):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("print('hi')")])
    nb.metadata["kernelspec"] = {"name": regenerate.KERNEL, "display_name": "vlnrepro", "language": "python"}
    nbformat.write(nb, str(tmp_path / "quiet.ipynb"))
    regenerate.run_notebook(tmp_path / "quiet.ipynb", tmp_path, "smoke", "../shared/data", 0, timeout_s=60)
    assert TCP_WARNING not in "".join(capfd.readouterr())
    assert (tmp_path / "notebooks" / "quiet.ipynb").exists()


@pytest.mark.slow
def test_a1_with_default_parameters_from_notebooks_dir(tmp_path, capfd):
    """As Jupyter runs it: cwd notebooks/, default parameters; finds the data, writes to <repo>/results/smoke only."""
    import papermill as pm

    before = set(_tree(NOTEBOOKS))
    start = time.time() - 1.0  # file mtime granularity
    pm.execute_notebook(str(NOTEBOOKS / f"{A1}.ipynb"), str(tmp_path / f"{A1}.ipynb"), kernel_name=regenerate.KERNEL,
                        cwd=str(NOTEBOOKS), progress_bar=False, execution_timeout=600, config=regenerate.kernel_config())
    assert TCP_WARNING not in "".join(capfd.readouterr())
    outputs = json.dumps([c.get("outputs", []) for c in nbformat.read(tmp_path / f"{A1}.ipynb", as_version=4).cells])
    if (ROOT.parent / "shared" / "data" / "mp3d_connectivity").is_dir():
        assert SKIP_NOTE not in outputs
        assert load_results(SMOKE, "figures.json")[A1]["real_data"] is True
        assert (SMOKE / "A1_graph_stats.csv").stat().st_mtime >= start
    written = {p.name for p in SMOKE.glob("A1_*") if p.stat().st_mtime >= start}
    assert {"A1_benchmark_graph_stats.csv", "A1_benchmark_histograms.png"} <= written
    new_in_notebooks = [p for p in set(_tree(NOTEBOOKS)) - before if not (p.parent == NOTEBOOKS and p.suffix == ".ipynb")]
    assert not new_in_notebooks  # a new top-level .ipynb may be a colleague's new notebook, anything else is ours
    stray = [p for p in _tree(ROOT, prune=(SMOKE,)) if p.name.startswith("A1_") and p.suffix in (".csv", ".md", ".png")
             and p.stat().st_mtime >= start]
    assert not stray
