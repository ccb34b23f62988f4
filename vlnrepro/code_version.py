"""Version of the code behind a cached artifact: a digest of the vlnrepro sources a module imports, transitively.

A cache key that includes ``code_version("vlnrepro.predictor.train")`` changes whenever ``predictor/train.py`` or
any vlnrepro module it imports (directly, lazily inside a function, or through further imports) changes, and
stays the same when unrelated modules change. Sources are compared as syntax trees with docstrings removed, so
comments, docstrings and formatting do not invalidate caches; any change to code does (this module itself is not
followed: changing how versions are computed is not a change of what they version). Imports are followed
statically (``import vlnrepro.x``, ``from vlnrepro.x import y``, relative imports); importing a package means
its ``__init__.py`` (and what that imports); parent packages of an imported module are not added.
"""

from __future__ import annotations

import ast
import hashlib
from functools import lru_cache
from pathlib import Path

PACKAGE = "vlnrepro"
PACKAGE_ROOT = Path(__file__).resolve().parent
NOT_FOLLOWED = frozenset({"vlnrepro.code_version"})  # the versioning tool itself produces nothing cached


def module_file(module: str, root: Path = PACKAGE_ROOT) -> Path | None:
    """Source file of a vlnrepro module or package under root (None when it is not one)."""
    parts = module.split(".")
    if parts[0] != PACKAGE:
        return None
    base = root.joinpath(*parts[1:])
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _absolute(module: str, node: ast.ImportFrom, is_package: bool) -> str:
    """Absolute module name of a (possibly relative) from-import inside `module`."""
    if not node.level:
        return node.module or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _stamp(path: Path) -> tuple[str, int, int]:
    """(path, mtime_ns, size): memoized parses are redone whenever a file changes."""
    st = path.stat()
    return str(path), st.st_mtime_ns, st.st_size


@lru_cache(maxsize=4096)
def _parse(stamp: tuple[str, int, int]) -> ast.Module:
    """The syntax tree of a source file (memoized per file version; callers must not modify it)."""
    path = Path(stamp[0])
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def direct_imports(module: str, root: Path = PACKAGE_ROOT) -> set[str]:
    """vlnrepro modules a module's source imports anywhere in its body."""
    path = module_file(module, root)
    if path is None:
        return set()
    return set(_direct_imports(module, _stamp(path), root))


@lru_cache(maxsize=4096)
def _direct_imports(module: str, stamp: tuple[str, int, int], root: Path) -> frozenset[str]:
    """direct_imports of one file version (memoized)."""
    path = Path(stamp[0])
    tree = _parse(stamp)
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _absolute(module, node, path.name == "__init__.py")
            names = [target] + [f"{target}.{a.name}" for a in node.names]  # `from pkg import submodule`
        else:
            continue
        found.update(n for n in names if n not in NOT_FOLLOWED and module_file(n, root) is not None)
    found.discard(module)
    return frozenset(found)


def module_closure(*modules: str, root: Path = PACKAGE_ROOT) -> list[str]:
    """Sorted vlnrepro modules the given ones import, transitively, themselves included."""
    seen: set[str] = set()
    todo = [m for m in modules]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        if module_file(m, root) is None:
            raise ValueError(f"code_version: {m!r} is not a module of {root}")
        seen.add(m)
        todo.extend(direct_imports(m, root) - seen)
    return sorted(seen)


def _normalized_source(path: Path) -> str:
    """The module's syntax tree without docstrings or positions (comments and formatting drop out)."""
    return _normalized(_stamp(path))


@lru_cache(maxsize=4096)
def _normalized(stamp: tuple[str, int, int]) -> str:
    """_normalized_source of one file version (memoized)."""
    tree = ast.parse(Path(stamp[0]).read_text(encoding="utf-8"), filename=stamp[0])
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree, include_attributes=False)


def code_version(*modules: str, root: Path = PACKAGE_ROOT, length: int = 12) -> str:
    """Hex digest of the normalized sources of the modules' import closure."""
    h = hashlib.sha256()
    for m in module_closure(*modules, root=root):
        h.update(f"#{m}\n".encode())
        h.update(_normalized_source(module_file(m, root)).encode())  # type: ignore[arg-type]
    return h.hexdigest()[:length]
