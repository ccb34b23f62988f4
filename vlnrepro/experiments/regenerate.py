"""Regenerate every table and figure: run the parameterized notebooks with papermill, resumably."""

from __future__ import annotations

import ast
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from tqdm import tqdm
from traitlets.config import Config

from vlnrepro.config import CONFIG_DIR, load_profile
from vlnrepro.experiments.paper import REPO_ROOT
from vlnrepro.io_utils import DataError, atomic_write_json, read_cache_usage, read_json

NOTEBOOK_DIR = REPO_ROOT / "notebooks"
STATUS_FILE = "status.json"
CACHE_REPORT_FILE = "cache_report.json"  # per notebook of the latest regeneration: every cache entry reused or built
KERNEL = "vlnrepro"
SUMMARY_PREFIX = "99_"
# notebooks that read what other notebooks build (the agent walkthrough reads notebook 03's predictor and the
# agent tables' trained runs; F_trajectories_and_waypoints replays Table 4's runs and reads its cached evaluations):
# they run after every other notebook but the summary, so they reuse those runs instead of training them first
LATE = ("00_agent_walkthrough", "F_trajectories_and_waypoints")
SET_BY_REPRODUCE = ("profile", "data_root", "output_dir", "seed")  # the parameters every run is given


@dataclass(frozen=True)
class NotebookResult:
    """Outcome of one notebook run."""

    name: str
    status: str  # ok | failed | skipped (up to date)
    seconds: float
    error: str = ""
    cache: tuple[dict, ...] = ()  # cache lookups during the run: {what, key, reused, log} (vlnrepro.io_utils.log_cache_use)
    params: tuple[tuple[str, Any], ...] = ()  # the extra parameters it ran with (recorded or given)

    def cache_counts(self) -> dict[str, dict[str, int]]:
        """{'reused' | 'built': {what: count}}."""
        out: dict[str, dict[str, int]] = {"reused": {}, "built": {}}
        for rec in self.cache:
            side = out["reused" if rec.get("reused") else "built"]
            side[rec.get("what", "?")] = side.get(rec.get("what", "?"), 0) + 1
        return out


def discover(only: Sequence[str] = (), notebook_dir: Path = NOTEBOOK_DIR) -> list[Path]:
    """Notebooks in run order; `only` keeps those whose stem equals or starts with one of the names."""
    books = sorted((p for p in notebook_dir.glob("*.ipynb") if not p.name.startswith(".")),
                   key=lambda p: (p.stem.startswith(SUMMARY_PREFIX), p.stem in LATE, p.stem))  # the summary reads all others: last
    if only:
        books = [p for p in books if any(p.stem == n or p.stem.startswith(n) for n in only)]
        if not books:
            raise SystemExit(f"--only {' '.join(only)}: no notebook matches in {notebook_dir}")
    return books


def library_hash() -> str:
    """Hash of the library's sources and profile files (any code change reruns the notebooks)."""
    h = hashlib.sha256()
    for src in sorted([*(REPO_ROOT / "vlnrepro").rglob("*.py"), *CONFIG_DIR.glob("*.yaml")]):
        h.update(src.relative_to(REPO_ROOT).as_posix().encode())
        h.update(src.read_bytes())
    return h.hexdigest()[:20]


def input_hash(notebook: Path, profile: str, data_root: str, seed: int, library: str,
               params: Mapping[str, Any] | None = None) -> str:
    """Hash of everything a notebook's outputs depend on: itself, profile, data root, seed, library, extra parameters."""
    h = hashlib.sha256()
    h.update(notebook.read_bytes())
    h.update(f"{profile}|{data_root}|{seed}|{Path(data_root).exists()}|{library}".encode())
    if params:
        h.update(json.dumps(dict(params), sort_keys=True).encode())
    return h.hexdigest()[:20]


def _failure_text(exc: BaseException) -> str:
    """Which cell failed and why (papermill execution errors carry the cell index)."""
    cell = getattr(exc, "exec_count", None)
    index = getattr(exc, "cell_index", None)
    ename, evalue = getattr(exc, "ename", type(exc).__name__), getattr(exc, "evalue", str(exc))
    where = f"cell {index} of the executed copy (execution count {cell})" if index is not None else "before execution"
    return f"{where}: {ename}: {str(evalue)[:500]}"


def recorded_params(executed: Path) -> dict[str, Any]:
    """The extra parameters papermill injected into an executed copy (those beyond SET_BY_REPRODUCE; {} when the copy
    or its injected cell is absent): what its committed outputs were made with, e.g. Table 4's `rows`."""
    if not executed.exists():
        return {}
    try:
        cells = json.loads(executed.read_text())["cells"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DataError(executed, "cells", f"not a notebook ({exc})") from exc
    out: dict[str, Any] = {}
    for cell in cells:
        if "injected-parameters" not in cell.get("metadata", {}).get("tags", []):
            continue
        try:
            body = ast.parse("".join(cell.get("source", ""))).body
        except SyntaxError as exc:
            raise DataError(executed, "injected-parameters", f"not Python ({exc.msg}, line {exc.lineno})") from exc
        for node in body:
            if not (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)):
                raise DataError(executed, "injected-parameters", f"line {node.lineno} is not `name = value`")
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError as exc:
                raise DataError(executed, f"injected-parameters.{node.targets[0].id}", f"not a literal ({exc})") from exc
    return {k: v for k, v in out.items() if k not in SET_BY_REPRODUCE}


# run by every kernel that `reproduce` starts, before the notebook's first cell (progress_to_terminal)
KERNEL_STARTUP = "from vlnrepro.experiments.regenerate import progress_to_terminal; progress_to_terminal()"


def kernel_config() -> Config:
    """Kernel config for papermill: IPC transport (no TCP ports, no 'running over TCP without encryption'), and the
    kernel's progress bars sent to the terminal of `reproduce` (KERNEL_STARTUP)."""
    return Config({"KernelManager": {"transport": "ipc"},
                   "NotebookClient": {"extra_arguments": [f"--IPKernelApp.exec_lines={KERNEL_STARTUP}"]}})


def progress_to_terminal() -> None:
    """Make the tqdm bars of this kernel (`tqdm`, `tqdm.auto`: text bars, or widgets under Jupyter) write text bars to the
    kernel's own stderr, the terminal of the process that started it, instead of the notebook: an executed copy then
    holds no progress output nor widget state, the same for a cold and a warm regeneration, while warnings and other
    stderr output stay in it. Worker processes it spawns (fresh interpreters, whose stderr is the notebook's) start with
    TQDM_DISABLE=1: their bars are dropped, the kernel's bar over their jobs stays on the terminal. Run before the
    library is imported (KERNEL_STARTUP)."""
    import os
    import sys

    import tqdm as tqdm_module
    import tqdm.auto
    import tqdm.autonotebook
    import tqdm.std

    copy = getattr(sys.stderr, "_original_stdstream_copy", None)  # ipykernel forwards fd 2 to the notebook; this is the terminal
    terminal = os.fdopen(os.dup(copy), "w", buffering=1) if copy is not None else sys.__stderr__

    class TerminalTqdm(tqdm.std.tqdm):  # type: ignore[misc]
        """A text tqdm bar on the terminal unless given a file."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            kwargs["file"] = kwargs.get("file") or terminal
            kwargs.setdefault("disable", False)  # TQDM_DISABLE below is for the workers
            super().__init__(*args, **kwargs)

    def trange(*args: Any, **kwargs: Any) -> TerminalTqdm:
        """tqdm.trange on the terminal."""
        return TerminalTqdm(range(*args), **kwargs)

    for module in (tqdm_module, tqdm.auto, tqdm.autonotebook):
        module.tqdm, module.trange = TerminalTqdm, trange
    os.environ["TQDM_DISABLE"] = "1"  # read by tqdm when a spawned worker imports it (this process has: no effect here)


def run_notebook(notebook: Path, out_dir: Path, profile: str, data_root: str, seed: int, timeout_s: int,
                 params: Mapping[str, Any] | None = None) -> None:
    """Execute one notebook with papermill into out_dir/notebooks/ (cwd = repo root); params: extra parameters."""
    import papermill as pm

    executed = out_dir / "notebooks" / notebook.name
    executed.parent.mkdir(parents=True, exist_ok=True)
    pm.execute_notebook(
        str(notebook),
        str(executed),
        parameters={"profile": profile, "data_root": data_root, "output_dir": str(out_dir.relative_to(REPO_ROOT)) if out_dir.is_relative_to(REPO_ROOT) else str(out_dir), "seed": seed, **dict(params or {})},
        kernel_name=KERNEL,
        cwd=str(REPO_ROOT),
        execution_timeout=timeout_s,
        progress_bar=False,
        log_output=False,
        config=kernel_config(),
        # a cell's stdout (and its stderr) as one output however the kernel chunked it: cold and warm runs write the same
        coalesce_streams=True,
    )


def reproduce(
    profile: str,
    only: Sequence[str] = (),
    data_root: str = "../shared/data",
    seed: int | None = None,
    output_root: Path = REPO_ROOT / "results",
    force: bool = False,
    params: Mapping[str, Any] | None = None,
    recorded: bool = True,
) -> list[NotebookResult]:
    """Run the notebooks of a profile; finished, unchanged notebooks are skipped; keeps going past failures.

    params: extra papermill parameters (e.g. {"rows": ["4"]} for the agent tables), given to every notebook run.
    recorded: each notebook first takes the extra parameters its executed copy under <output_root>/<profile>/notebooks
    records (`recorded_params`), so that a fresh clone regenerates the committed outputs (e.g. Table 4 without the row
    it has not trained); `params` override them, and recorded=False runs the notebooks' own defaults."""
    cfg = load_profile(profile)
    seed = cfg.seed if seed is None else seed
    out_dir = Path(output_root) / profile
    out_dir.mkdir(parents=True, exist_ok=True)
    status_path = out_dir / STATUS_FILE
    status = read_json(status_path) if status_path.exists() else {}
    results = []
    books = discover(only)
    library = library_hash()
    bar = tqdm(books, desc=f"reproduce[{profile}]", unit="notebook")
    for nb in bar:
        bar.set_postfix_str(nb.stem)
        nb_params = {**(recorded_params(out_dir / "notebooks" / nb.name) if recorded else {}), **dict(params or {})}
        key = input_hash(nb, profile, data_root, seed, library, nb_params)
        prev = status.get(nb.stem, {})
        if not force and prev.get("status") == "ok" and prev.get("input_hash") == key:
            results.append(NotebookResult(nb.stem, "skipped", 0.0))
            continue
        t0 = time.time()
        try:
            run_notebook(nb, out_dir, profile, data_root, seed, cfg.notebook_timeout_s, nb_params)
            status_text, error = "ok", ""
        except Exception as exc:  # keep going past a failing notebook, report it at the end
            status_text, error = "failed", _failure_text(exc)
        usage = tuple(read_cache_usage(out_dir / "cache", since=t0)) if (out_dir / "cache").exists() else ()
        res = NotebookResult(nb.stem, status_text, time.time() - t0, error, usage, tuple(sorted(nb_params.items())))
        results.append(res)
        status[nb.stem] = {"status": res.status, "seconds": round(res.seconds, 1), "input_hash": key, "error": res.error,
                           "cache": res.cache_counts(), "params": nb_params}
        atomic_write_json(status_path, status)
        _record_cache_report(out_dir / CACHE_REPORT_FILE, res)
    return results


def _record_cache_report(path: Path, res: NotebookResult) -> None:
    """Keep the cache entries a notebook reused / built in <out_dir>/cache_report.json (one key per notebook)."""
    report_data = read_json(path) if path.exists() else {}
    report_data[res.name] = {"counts": res.cache_counts(),
                             "entries": [{k: r.get(k) for k in ("what", "key", "reused", "log")} for r in res.cache]}
    atomic_write_json(path, report_data)


def report(results: Sequence[NotebookResult]) -> str:
    """Printable summary of a regeneration."""
    lines = []
    for r in results:
        lines.append(f"{r.name:<45} {r.status:<8} {r.seconds:8.1f} s")
        if r.params:
            lines.append("    params: " + ", ".join(f"{k}={json.dumps(v)}" for k, v in r.params))
        if r.cache:
            c = r.cache_counts()
            fmt = lambda d: ", ".join(f"{k} {v}" for k, v in sorted(d.items())) or "none"  # noqa: E731
            lines.append(f"    cache reused: {fmt(c['reused'])}; built: {fmt(c['built'])}")
    failed = [r for r in results if r.status == "failed"]
    if failed:
        lines.append(f"\n{len(failed)} notebook(s) FAILED:")
        lines += [f"  {r.name}: {r.error}" for r in failed]
    return "\n".join(lines)
