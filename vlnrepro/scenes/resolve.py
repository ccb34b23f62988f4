"""One scene resolver: a scene id from an episode file or the code -> a Scene, safely.

- Declared benchmark ids (`bench_{split}_{i:03d}`, or `bench/<id>` as episode files write them) -> the procedural
  house of that id (`vlnrepro.scenes.benchmark.benchmark_house`: same seed, same generator, cached by a checked slug).
- Any other id -> a mesh file under one of the scenes roots, Habitat's layout (`mp3d/{scan}/{scan}.glb` relative
  to `data/scene_datasets/`), read with `vlnrepro.scenes.io.load_scene` (trimesh). Absolute ids, '..', and
  anything whose resolved path (symlinks followed) leaves its root are refused; an id found nowhere is a
  DataError naming the episode file, the field and the roots searched. Nothing is ever procedurally
  generated for a non-benchmark id.

Axes of a mesh file (converted to ours: y up, front -z), first that applies:
1. Habitat's stage config beside the mesh, `<stem>.stage_config.json` ("up", "front"), inside the same root;
2. a Habitat dataset layout of `layout_axes`: ids under `mp3d/` are Matterport3D meshes, which Habitat-sim reads
   as z-up (up [0,0,1], front [0,1,0]; Habitat position = (x, z, -y) of the mesh, as for the MP3D graphs);
3. glTF's own convention, y-up.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Sequence

from vlnrepro.io_utils import DataError, relative_path_problem
from vlnrepro.scenes.benchmark import BENCHMARK_ID_RE, Declared, benchmark_house, benchmark_id_of, is_benchmark_id
from vlnrepro.scenes.house import HouseConfig
from vlnrepro.scenes.io import GENERIC_SUFFIXES, axes_rotation, load_scene, read_stage_axes, stage_config_path
from vlnrepro.scenes.scene import Scene

Vec3 = tuple[float, float, float]
SCENE_FILE_SUFFIXES = GENERIC_SUFFIXES + (".npz",)
Y_UP: tuple[Vec3, Vec3] = ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0))
HABITAT_LAYOUT_AXES: tuple[tuple[str, Vec3, Vec3], ...] = (("mp3d/", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),)


@dataclass(frozen=True)
class SceneRef:
    """Where a scene id resolved to: a benchmark house, or a mesh file (resolved path) with its axes."""

    scene_id: str
    kind: str  # "benchmark" | "file"
    path: Path | None = None
    up: Vec3 = Y_UP[0]
    front: Vec3 = Y_UP[1]
    axes_source: str = "gltf y-up"


@dataclass(frozen=True)
class SceneResolver:
    """Scene ids -> Scenes: declared benchmark ids -> procedural houses; other ids -> mesh files under `roots`.

    declared: the benchmark ids accepted as houses (a set, a pattern, None = all the benchmark declares,
      frozenset() = none, i.e. only files).
    """

    roots: tuple[Path, ...] = ()
    cache_dir: Path | None = None
    house_config: HouseConfig = HouseConfig()
    declared: Declared = None
    layout_axes: tuple[tuple[str, Vec3, Vec3], ...] = HABITAT_LAYOUT_AXES

    @staticmethod
    def make(roots: Sequence[str | Path] | str | Path | None = None, cache_dir: str | Path | None = None,
             house_config: HouseConfig = HouseConfig(), declared: Declared = None) -> "SceneResolver":
        """A resolver from loose arguments (one root or several, paths as str)."""
        if roots is None:
            roots = ()
        elif isinstance(roots, (str, Path)):
            roots = (roots,)
        if declared is not None and not isinstance(declared, re.Pattern):
            declared = frozenset(declared)
        return SceneResolver(tuple(Path(r) for r in roots), None if cache_dir is None else Path(cache_dir), house_config, declared)

    def locate(self, scene_id: str, source: str | Path = "<scene_id>", field: str = "scene_id") -> SceneRef:
        """Resolve an id without loading it; DataError(source, field, ...) when it is unsafe or unknown."""
        problem = relative_path_problem(scene_id)
        if problem is not None:
            raise DataError(source, field, problem)
        if is_benchmark_id(scene_id, self.declared):
            return SceneRef(benchmark_id_of(scene_id), "benchmark")
        suffix = PurePosixPath(scene_id).suffix.lower()
        if suffix not in SCENE_FILE_SUFFIXES:
            raise DataError(source, field, self._unknown(scene_id, f"not a scene file ({', '.join(SCENE_FILE_SUFFIXES)})"))
        for root in self.roots:
            path = _contained(root, scene_id, source, field)
            if path is not None:
                up, front, how = self._axes(root, scene_id, source)
                return SceneRef(scene_id, "file", path, up, front, how)
        raise DataError(source, field, self._unknown(scene_id, "no such file"))

    def load(self, scene_id: str, source: str | Path = "<scene_id>", field: str = "scene_id") -> Scene:
        """The Scene of an id (see the module docstring); its scene_id is the id as given (house id for benchmarks)."""
        ref = self.locate(scene_id, source, field)
        if ref.kind == "benchmark":
            return benchmark_house(ref.scene_id, self.cache_dir, self.house_config, self.declared, source)
        scene = load_scene(ref.path, ref.up, ref.front)
        scene.metadata["axes_source"] = ref.axes_source
        return dataclasses.replace(scene, scene_id=ref.scene_id)

    def _axes(self, root: Path, scene_id: str, source: str | Path) -> tuple[Vec3, Vec3, str]:
        """(up, front, where they came from) of a mesh file (stage config, dataset layout, glTF default)."""
        cfg_rel = str(stage_config_path(PurePosixPath(scene_id)))
        cfg = _contained(root, cfg_rel, source, "scene_id (stage config)")
        if cfg is not None:
            axes = read_stage_axes(cfg)
            if axes is not None:
                try:
                    axes_rotation(*axes)
                except ValueError as exc:
                    raise DataError(cfg, "front", str(exc)) from None
                return tuple(axes[0]), tuple(axes[1]), f"stage config {cfg_rel}"  # type: ignore[return-value]
        for prefix, up, front in self.layout_axes:
            if scene_id.startswith(prefix):
                return up, front, f"Habitat layout {prefix}"
        return Y_UP[0], Y_UP[1], "gltf y-up"

    def _unknown(self, scene_id: str, why: str) -> str:
        """The message of an unknown id: what was searched, and a hint for undeclared benchmark-like ids."""
        roots = ", ".join(str(r) for r in self.roots) or "none (pass --scenes-dir)"
        msg = f"unknown scene id {scene_id!r}: not a declared benchmark house and {why}; scenes roots searched: {roots}"
        if BENCHMARK_ID_RE.fullmatch(benchmark_id_of(scene_id)):
            msg += " (it looks like a benchmark house id but is not among the declared ids: declare its pool, e.g. --profile or declared=...)"
        return msg


def _contained(root: Path, rel: str, source: str | Path, field: str) -> Path | None:
    """root/rel resolved (symlinks followed) if it is a file; None if absent; DataError if it resolves outside root."""
    base = Path(root).resolve()
    candidate = base / rel
    if not (candidate.exists() or candidate.is_symlink()):
        return None
    try:
        real = candidate.resolve()
    except (OSError, RuntimeError) as exc:  # symlink loops
        raise DataError(source, field, f"{rel!r} cannot be resolved: {exc}") from None
    if not real.is_relative_to(base):
        raise DataError(source, field, f"{rel!r} resolves to {real}, outside its scenes root {base}")
    return real if real.is_file() else None


def get_scene(scene_id: str, cache_dir: str | Path | None = None, config: HouseConfig = HouseConfig(), *,
              scenes_dir: Sequence[str | Path] | str | Path | None = None, declared: Declared = None,
              source: str | Path = "<scene_id>") -> Scene:
    """The scene of an id through SceneResolver: a declared benchmark house (cached in cache_dir) or a file under scenes_dir."""
    return SceneResolver.make(scenes_dir, cache_dir, config, declared).load(scene_id, source)
