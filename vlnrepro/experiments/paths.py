"""Notebook path parameters: a relative `data_root` / `output_dir` is relative to the repository root.

papermill runs the notebooks with cwd = repository root, Jupyter opened interactively with cwd = `notebooks/`;
`resolve_notebook_paths` makes both see the same folders.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

PROJECT_NAME = "vlnrepro"


def is_repo_root(path: Path) -> bool:
    """Whether `path` holds this project's pyproject.toml."""
    pyproject = path / "pyproject.toml"
    try:
        return tomllib.loads(pyproject.read_text()).get("project", {}).get("name") == PROJECT_NAME
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def find_repo_root(cwd: str | os.PathLike | None = None) -> Path:
    """The repository root: above this (editable-installed) package, else above `cwd` (default: the cwd)."""
    starts = [Path(__file__).resolve().parent, Path(os.getcwd() if cwd is None else cwd).resolve()]
    for start in starts:
        for folder in (start, *start.parents):
            if is_repo_root(folder):
                return folder
    raise FileNotFoundError(
        f"vlnrepro repository root not found: no pyproject.toml with name = {PROJECT_NAME!r} above "
        f"{starts[0]} or {starts[1]}; pass absolute data_root / output_dir paths instead")


def repo_path(path: str | os.PathLike, cwd: str | os.PathLike | None = None,
              root: str | os.PathLike | None = None) -> str:
    """`path` as seen from `cwd` when a relative `path` means relative to the repository root; absolute unchanged."""
    if os.path.isabs(path):
        return os.fspath(path)
    cwd = os.getcwd() if cwd is None else os.fspath(cwd)
    root = find_repo_root(cwd) if root is None else root
    return os.path.relpath(Path(root) / path, Path(cwd).resolve())


def resolve_notebook_paths(data_root: str | os.PathLike, output_dir: str | os.PathLike,
                           cwd: str | os.PathLike | None = None) -> tuple[str, str]:
    """(data_root, output_dir) for the kernel's cwd: unchanged from the repository root, fixed from `notebooks/`."""
    return repo_path(data_root, cwd), repo_path(output_dir, cwd)
