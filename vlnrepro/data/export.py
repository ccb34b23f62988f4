"""Export a profile's benchmark in the layout Habitat / VLN-CE configs point at (`python -m vlnrepro export-benchmark`).

Layout under the output folder DIR (`<scene>` = the house id without `bench/`, e.g. `bench_train_000`):

- `scene_datasets/vlnrepro/<scene>/<scene>.glb`: the house, glTF binary in Habitat coordinates (y up, metres), one
  mesh per material. Plain materials are PBR base colours (metallic 0, roughness 1). Procedural patterns (checker,
  stripes, tiles, wood, noise) are baked into one repeating 256 x 256 base-colour texture per material, the
  renderer's own pattern table (`vlnrepro.environment.texture.PatternTable`, 16 levels) with planar UVs in its
  surface frame, so `Renderer` draws the same texels from the file. A glTF vertex holds one UV: a house vertex
  shared by faces of different pattern planes is written once per plane (the file has more vertices than the
  house mesh, the same distinct positions and triangles). Beside it `<scene>.stage_config.json` (Habitat stage
  config: up +y, front -z).
- `datasets/R2R_bench/<split>/<split>.json.gz`, `<split>_gt.json.gz`, `<split>_bertidx.json.gz` (R2R-CE layout and
  schema, VLN-BERT's WordPiece variant) and the same for `datasets/RxR_bench/` (RxR-style paths, same schema).
  `scene_id` is relative to `scene_datasets/`: `vlnrepro/<scene>/<scene>.glb` (like MP3D's `mp3d/<scan>/<scan>.glb`).
  As in the benchmark's own files, the test split keeps its goals and reference paths.
- `graphs/habitat/<scene>.json`: the constructed (Habitat-style) graph, Habitat-MP3D format;
  `graphs/mp3d/<scene>.json`: the raw MP3D-like graph in the same format (both folders read with
  `vlnrepro.graphs.load_habitat_graph(folder)`); `graphs/connectivity/<scene>_connectivity.json`: the raw graph in
  MP3D connectivity format with camera heights and poses (`vlnrepro.graphs.load_mp3d_connectivity(folder)`).
- `export.json`: profile, seed, houses per split, episodes per dataset and split.

VLN-CE: `DATASET.DATA_PATH: DIR/datasets/R2R_bench/{split}/{split}.json.gz`, `DATASET.SCENES_DIR: DIR/scene_datasets`.
vlnrepro: `python -m vlnrepro evaluate --dataset-file DIR/datasets/R2R_bench/val_unseen/val_unseen.json.gz
--scenes-dir DIR/scene_datasets --agent oracle`. Files are written atomically; files of an earlier export into the
same DIR that this one does not write are left in place.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import networkx as nx
import numpy as np
import trimesh
from tqdm.auto import tqdm

from vlnrepro.config import Profile
from vlnrepro.data.episodes import Episode, load_episode_file, load_gt, save_episodes, save_gt
from vlnrepro.environment.texture import PATTERN_LEVELS, PATTERN_TILE, PatternTable, dominant_axis, pattern_id, surface_coords
from vlnrepro.io_utils import DataError, atomic_write_bytes, atomic_write_json
from vlnrepro.scenes.scene import Material, Scene

SCENE_DATASET = "vlnrepro"  # folder under scene_datasets/, the first part of every exported scene_id
DATASET_DIRS = {"r2r": "R2R_bench", "rxr": "RxR_bench"}
EPISODE_VARIANTS = ("", "_bertidx")  # <split>.json.gz (word ids) and <split>_bertidx.json.gz (WordPiece ids)
FORMAT = "vlnrepro-benchmark-export-1"
PathLike = str | os.PathLike


# ---------------------------------------------------------------- names and paths


def scene_name(house_id: str) -> str:
    """The exported scene name of a house id ('bench/bench_train_000' or 'bench_train_000' -> 'bench_train_000')."""
    from vlnrepro.scenes.benchmark import BENCHMARK_ID_RE, benchmark_id_of

    name = benchmark_id_of(house_id)
    if not BENCHMARK_ID_RE.fullmatch(name):
        raise ValueError(f"{house_id!r} is not a benchmark house id (bench_<split>_<iii>)")
    return name


def scene_rel_path(scene: str) -> str:
    """scene_id of an exported house, relative to scene_datasets/: 'vlnrepro/<scene>/<scene>.glb'."""
    return f"{SCENE_DATASET}/{scene}/{scene}.glb"


def default_cache_dir(profile: str) -> Path:
    """A profile's cache folder, as the notebooks and the train / evaluate commands use it: results/<profile>/cache."""
    return Path("results") / profile / "cache"


# ---------------------------------------------------------------- houses as glTF


def pattern_image(material: Material, table: PatternTable) -> np.ndarray:
    """(256, 256, 3) uint8 tile of a patterned material: the renderer's pattern levels in its colours (row = b, column = a)."""
    levels = table.table[table.offsets[pattern_id(material.pattern)]:][: table.side * table.side].reshape(table.side, table.side)
    c1 = np.asarray(material.color, np.float64)
    c2 = np.asarray(material.color2 if material.color2 is not None else material.color, np.float64)
    w = np.arange(PATTERN_LEVELS, dtype=np.float64)[:, None] / (PATTERN_LEVELS - 1)
    palette = np.clip(np.round((c1 + w * (c2 - c1)) * 255.0), 0, 255).astype(np.uint8)
    return palette[levels]


def planar_uv(vertices: np.ndarray, axis: np.ndarray, pattern_scale: float) -> np.ndarray:
    """(N, 2) UVs of vertices in the pattern frame of their face's dominant axis (one texture = PATTERN_TILE periods)."""
    v = np.asarray(vertices, np.float64)
    a, b = surface_coords(v[:, 0], v[:, 1], v[:, 2], np.asarray(axis))
    inv = 1.0 / (pattern_scale * PATTERN_TILE) if pattern_scale > 0 else 0.0
    return np.stack([a * inv, 1.0 - b * inv], axis=1)  # trimesh's convention: v = 0 is the image's bottom row


def _image(pixels: np.ndarray) -> Any:
    """uint8 (H, W, 3) array -> PIL image."""
    from PIL import Image

    return Image.fromarray(np.ascontiguousarray(pixels, dtype=np.uint8), mode="RGB")


def _pbr(material: Material, texture: np.ndarray | None = None) -> trimesh.visual.material.PBRMaterial:
    """Opaque, rough, non-metallic, double-sided glTF material: a base-colour texture (white factor) or the flat colour."""
    rgba = [255] * 4 if texture is not None else [int(round(255 * c)) for c in material.color] + [255]
    return trimesh.visual.material.PBRMaterial(name=material.name, baseColorFactor=rgba, metallicFactor=0.0, roughnessFactor=1.0,
                                               doubleSided=True, baseColorTexture=None if texture is None else _image(texture))


def material_geometry(scene: Scene, k: int, axis: np.ndarray, table: PatternTable, bake_patterns: bool = True) -> trimesh.Trimesh | None:
    """The faces of material k as one textured or flat-coloured trimesh (None when no face uses it)."""
    idx = np.flatnonzero(scene.face_material == k)
    if not len(idx):
        return None
    mat = scene.materials[k]
    v_all, f_all = np.asarray(scene.mesh.vertices, np.float64), np.asarray(scene.mesh.faces, np.int64)
    if mat.texture >= 0 and scene.face_uv is not None and mat.texture < len(scene.textures):  # a UV-textured mesh: per corner
        verts = v_all[f_all[idx]].reshape(-1, 3)
        uv = np.asarray(scene.face_uv[idx], np.float64).reshape(-1, 2)
        visual = trimesh.visual.TextureVisuals(uv=uv, material=_pbr(mat, np.asarray(scene.textures[mat.texture])[..., :3]))
        return trimesh.Trimesh(vertices=verts, faces=np.arange(len(verts)).reshape(-1, 3), visual=visual, process=False)
    if bake_patterns and pattern_id(mat.pattern) != 0:  # one vertex per (house vertex, pattern plane)
        keys = f_all[idx] * 3 + axis[idx, None].astype(np.int64)
        used, inverse = np.unique(keys, return_inverse=True)
        verts = v_all[used // 3]
        visual = trimesh.visual.TextureVisuals(uv=planar_uv(verts, used % 3, mat.pattern_scale), material=_pbr(mat, pattern_image(mat, table)))
        return trimesh.Trimesh(vertices=verts, faces=inverse.reshape(-1, 3), visual=visual, process=False)
    used, inverse = np.unique(f_all[idx], return_inverse=True)
    visual = trimesh.visual.TextureVisuals(material=_pbr(mat))
    return trimesh.Trimesh(vertices=v_all[used], faces=inverse.reshape(-1, 3), visual=visual, process=False)


def house_glb(scene: Scene, bake_patterns: bool = True) -> bytes:
    """glTF binary of a scene: one node per material (see the module docstring; bake_patterns=False: base colours only)."""
    out = trimesh.Scene()
    axis = dominant_axis(np.asarray(scene.mesh.face_normals))
    table = PatternTable()
    for k in range(len(scene.materials)):
        geom = material_geometry(scene, k, axis, table, bake_patterns)
        if geom is not None:
            out.add_geometry(geom, node_name=f"m{k:03d}", geom_name=f"m{k:03d}")
    return out.export(file_type="glb")


def stage_config(scene: str) -> dict[str, Any]:
    """Habitat stage config of an exported house: its glb, y up, front -z, metres."""
    return {"render_asset": f"{scene}.glb", "up": [0.0, 1.0, 0.0], "front": [0.0, 0.0, -1.0], "units_to_meters": 1.0}


def export_house(scene: Scene, out: PathLike, bake_patterns: bool = True) -> Path:
    """Write scene_datasets/vlnrepro/<scene>/<scene>.glb and its stage config under out; return the .glb path."""
    name = scene_name(scene.scene_id)
    glb = Path(out) / "scene_datasets" / scene_rel_path(name)
    atomic_write_bytes(glb, house_glb(scene, bake_patterns))
    atomic_write_json(glb.with_name(f"{name}.stage_config.json"), stage_config(name))
    return glb


def export_houses(profile: Profile, out: PathLike, cache_dir: PathLike, house_ids: Sequence[str], bake_patterns: bool = True) -> dict[str, Path]:
    """{scene: .glb path} of the given benchmark houses (from cache_dir/scenes, generated there when missing)."""
    from vlnrepro.scenes import HouseConfig, get_scene

    cfg = HouseConfig.from_profile(profile.scenes)
    return {scene_name(sid): export_house(get_scene(scene_name(sid), Path(cache_dir) / "scenes", cfg), out, bake_patterns)
            for sid in tqdm(house_ids, desc="houses -> glb", leave=False)}


# ---------------------------------------------------------------- episodes


def _check_episode(path: Path, ep: Episode, gt: Mapping[Any, Any] | None) -> None:
    """DataError unless the episode has everything R2R-CE files hold (and, with gt, its dense ground truth)."""
    missing = [name for name, value in (("info.geodesic_distance", ep.geodesic_distance), ("goals", ep.goals or None),
                                        ("reference_path", ep.reference_path), ("instruction.instruction_tokens", ep.instruction_tokens))
               if value is None]
    if missing:
        raise DataError(path, f"episode {ep.episode_id}.{missing[0]}", "missing (the benchmark build writes it)")
    if gt is not None and ep.episode_id not in gt:
        raise DataError(path, f"episode {ep.episode_id}", "no dense ground truth in the _gt file")


def exported_episode(ep: Episode) -> Episode:
    """The episode with its scene_id relative to scene_datasets/ ('bench/<id>' -> 'vlnrepro/<id>/<id>.glb')."""
    return dataclasses.replace(ep, scene_id=scene_rel_path(scene_name(ep.scene_id)))


def export_split(src: PathLike, dst_dir: PathLike, split: str, houses: set[str] | None = None) -> dict[str, Path]:
    """Rewrite one built split (episodes, _bertidx, _gt) into dst_dir/<split>_*.json.gz; houses: keep only their episodes."""
    src = Path(src)
    gt_src = src.with_name(f"{split}_gt.json.gz")
    gt = load_gt(gt_src)
    out: dict[str, Path] = {}
    kept: set[Any] = set()
    for variant in EPISODE_VARIANTS:
        path = src.with_name(f"{split}{variant}.json.gz")
        episodes, vocab = load_episode_file(path)
        for ep in episodes:
            _check_episode(path, ep, gt)
        episodes = [exported_episode(ep) for ep in episodes if houses is None or scene_name(ep.scene_id) in houses]
        kept = {ep.episode_id for ep in episodes}
        out[variant or "episodes"] = save_episodes(episodes, Path(dst_dir) / f"{split}{variant}.json.gz", vocab)
    out["gt"] = save_gt({k: v for k, v in gt.items() if k in kept}, Path(dst_dir) / f"{split}_gt.json.gz")
    return out


def export_episodes(profile: Profile, out: PathLike, cache_dir: PathLike, seed: int = 0, styles: Sequence[str] = ("r2r", "rxr"),
                    houses: set[str] | None = None) -> dict[str, dict[str, Path]]:
    """{style: {split: episodes path}}: the profile's benchmark episodes (built or reused under cache_dir/episodes), exported."""
    from vlnrepro.data.benchmark_episodes import build_benchmark_episodes

    result: dict[str, dict[str, Path]] = {}
    for style in styles:
        if style not in DATASET_DIRS:
            raise ValueError(f"episode style {style!r}: expected one of {sorted(DATASET_DIRS)}")
        built = build_benchmark_episodes(profile, Path(cache_dir) / "episodes", seed, style=style, cache_dir=cache_dir)
        root = Path(out) / "datasets" / DATASET_DIRS[style]
        result[style] = {split: export_split(path, root / split, split, houses)["episodes"]
                         for split, path in tqdm(built.items(), desc=f"{style} episodes", leave=False)}
    return result


# ---------------------------------------------------------------- graphs


def graph_paths(out: PathLike, scene: str) -> dict[str, Path]:
    """{"habitat", "mp3d", "connectivity"} files of one house's graphs under out/graphs/."""
    root = Path(out) / "graphs"
    return {"habitat": root / "habitat" / f"{scene}.json", "mp3d": root / "mp3d" / f"{scene}.json",
            "connectivity": root / "connectivity" / f"{scene}_connectivity.json"}


def export_graph_files(scene: str, raw: nx.Graph, habitat: nx.Graph, out: PathLike) -> dict[str, Path]:
    """Write one house's constructed and raw graphs (Habitat-MP3D format; the raw one also as MP3D connectivity)."""
    from vlnrepro.graphs.io import save_habitat_graph, save_mp3d_connectivity
    from vlnrepro.graphs.synthesis import RawGraphConfig

    paths = graph_paths(out, scene)
    save_habitat_graph(habitat, paths["habitat"])
    save_habitat_graph(raw, paths["mp3d"])
    save_mp3d_connectivity(raw, paths["connectivity"], default_height=RawGraphConfig().camera_height)
    return paths


def export_graphs(profile: Profile, out: PathLike, cache_dir: PathLike, seed: int = 0, houses: set[str] | None = None) -> dict[str, dict[str, Path]]:
    """{scene: graph files} of the profile's benchmark houses (vlnrepro.graphs.benchmark, cached under cache_dir/graphs)."""
    from vlnrepro.graphs.benchmark import benchmark_graphs

    graphs = benchmark_graphs(profile, cache_dir, seed)
    return {scene_name(sid): export_graph_files(scene_name(sid), g["raw"], g["habitat"], out)
            for sid, g in tqdm(sorted(graphs.items()), desc="graphs", leave=False) if houses is None or scene_name(sid) in houses}


# ---------------------------------------------------------------- whole export


def export_benchmark(profile: Profile, out: PathLike, seed: int = 0, cache_dir: PathLike | None = None, styles: Sequence[str] = ("r2r", "rxr"),
                     houses: Sequence[str] | None = None, bake_patterns: bool = True) -> dict[str, Any]:
    """Export houses, episodes and graphs of a profile's benchmark into out (module docstring); returns export.json's content.

    cache_dir: default results/<profile>/cache; houses: only these house ids (and their episodes), default all of the profile.
    """
    from vlnrepro.scenes import benchmark_scene_ids

    out = Path(out)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir(profile.name)
    by_split = {split: [scene_name(s) for s in ids] for split, ids in benchmark_scene_ids(profile.scenes).items()}
    every = [s for ids in by_split.values() for s in ids]
    keep = None if houses is None else {scene_name(h) for h in houses}
    if keep is not None and keep - set(every):
        raise ValueError(f"houses {sorted(keep - set(every))}: not among the {profile.name} profile's houses {every}")
    chosen = [s for s in every if keep is None or s in keep]
    glbs = export_houses(profile, out, cache, chosen, bake_patterns)
    graphs = export_graphs(profile, out, cache, seed, keep)
    episodes = export_episodes(profile, out, cache, seed, styles, keep)
    manifest = {
        "format": FORMAT, "profile": profile.name, "seed": int(seed), "scenes_dir": "scene_datasets",
        "houses": {split: [s for s in ids if s in glbs] for split, ids in by_split.items()},
        "scenes": {s: f"scene_datasets/{scene_rel_path(s)}" for s in glbs},
        "datasets": {style: {split: {"episodes": p.relative_to(out).as_posix(), "n_episodes": len(load_episode_file(p)[0])}
                             for split, p in splits.items()} for style, splits in episodes.items()},
        "graphs": {kind: f"graphs/{kind}" for kind in ("habitat", "mp3d", "connectivity")} if graphs else {},
    }
    atomic_write_json(out / "export.json", manifest)
    return manifest
