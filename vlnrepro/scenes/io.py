"""Scene files: our lossless format (<id>.npz + <id>.json, plus a <id>.glb for other viewers) and generic meshes.

Our format: `<id>.npz` holds vertices (V,3) float64, faces (F,3) int64, face_material (F,) int32, optional
face_uv (F,3,2) float32 and texture_<k> (H,W,3) uint8; `<id>.json` holds {"format", "scene_id", "materials",
"n_textures", "metadata"}. Generic meshes (.glb/.gltf/.obj/.ply) are read with trimesh: every geometry of the file
placed by its scene-graph transform, one Material per geometry material (or per distinct face colour).
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
import zipfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import trimesh

from vlnrepro.io_utils import DataError, atomic_save_npz, atomic_write_bytes, atomic_write_json, read_json
from vlnrepro.scenes.scene import Material, Scene

FORMAT = "vlnrepro-scene-1"
GENERIC_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
SAFE_STEM = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


# --------------------------------------------------------------------------------------------------- saving
def _file_stem(stem: str) -> str:
    """stem if it is a plain file name (letters, digits, '_', '-', '.'; no separators, not hidden), else ValueError."""
    if not SAFE_STEM.fullmatch(stem):
        raise ValueError(f"scene file stem {stem!r} is not a plain file name (pass save_scene(..., stem=...))")
    return stem


def save_scene(scene: Scene, directory: str | Path, glb: bool = True, stem: str | None = None) -> Path:
    """Write <stem>.npz + <stem>.json (lossless) and, if glb, <stem>.glb (stem: default the scene id); return the .npz path."""
    directory = Path(directory)
    stem = _file_stem(scene.scene_id if stem is None else stem)
    arrays: dict[str, np.ndarray] = {
        "vertices": np.asarray(scene.mesh.vertices),
        "faces": np.asarray(scene.mesh.faces),
        "face_material": np.asarray(scene.face_material),
    }
    if scene.face_uv is not None:
        arrays["face_uv"] = np.asarray(scene.face_uv)
    for k, tex in enumerate(scene.textures):
        arrays[f"texture_{k}"] = np.asarray(tex)
    npz = atomic_save_npz(directory / f"{stem}.npz", **arrays)
    doc = {"format": FORMAT, "scene_id": scene.scene_id, "materials": [dataclasses.asdict(m) for m in scene.materials],
           "n_textures": len(scene.textures), "metadata": scene.metadata}
    atomic_write_json(directory / f"{stem}.json", doc)
    if glb:
        atomic_write_bytes(directory / f"{stem}.glb", export_glb(scene))
    return npz


def _to_image(tex: np.ndarray) -> Any:
    """uint8 (H, W, 3) array -> PIL image."""
    from PIL import Image

    return Image.fromarray(np.ascontiguousarray(tex, dtype=np.uint8), mode="RGB")


def export_glb(scene: Scene) -> bytes:
    """glTF binary with one node per material (PBR base colour; textured materials with their image and UVs)."""
    out = trimesh.Scene()
    v_all, f_all = np.asarray(scene.mesh.vertices), np.asarray(scene.mesh.faces)
    for k, mat in enumerate(scene.materials):
        idx = np.flatnonzero(scene.face_material == k)
        if not len(idx):
            continue
        rgba = [int(round(255 * c)) for c in mat.color] + [255]
        if mat.texture >= 0 and scene.face_uv is not None and mat.texture < len(scene.textures):
            verts = v_all[f_all[idx]].reshape(-1, 3)
            faces = np.arange(len(verts)).reshape(-1, 3)
            uv = np.asarray(scene.face_uv[idx], np.float64).reshape(-1, 2)
            pbr = trimesh.visual.material.PBRMaterial(name=mat.name, baseColorTexture=_to_image(scene.textures[mat.texture]))
            visual = trimesh.visual.TextureVisuals(uv=uv, material=pbr)
        else:
            used, inverse = np.unique(f_all[idx], return_inverse=True)
            verts, faces = v_all[used], inverse.reshape(-1, 3)
            pbr = trimesh.visual.material.PBRMaterial(name=mat.name, baseColorFactor=rgba, metallicFactor=0.0, roughnessFactor=1.0)
            visual = trimesh.visual.TextureVisuals(material=pbr)
        geom = trimesh.Trimesh(vertices=verts, faces=faces, visual=visual, process=False)
        out.add_geometry(geom, node_name=f"m{k:03d}", geom_name=f"m{k:03d}")
    return out.export(file_type="glb")


# --------------------------------------------------------------------------------------------------- loading
def load_scene(path: str | Path, up: Sequence[float] | None = None, front: Sequence[float] | None = None) -> Scene:
    """Load our format (.npz or .json) or a generic mesh (.glb/.gltf/.obj/.ply) into Habitat coordinates.

    Generic meshes are taken as y-up (glTF's convention) unless `up`/`front` say otherwise or a sibling
    `<stem>.stage_config.json` (Habitat's stage config) gives "up" and "front"; the mesh is rotated so that
    up -> +y and front -> -z. Textured materials get Material(texture=k) with Scene.textures[k] the base-colour
    image times its base-colour factor (uint8 RGB), and Scene.face_uv in trimesh's convention (u right, v up:
    v = 0 is the bottom row of the image). A missing or unreadable file raises DataError naming it.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".npz", ".json"):
        return _load_ours(path.with_suffix(".npz"), path.with_suffix(".json"))
    if suffix in GENERIC_SUFFIXES:
        return _load_generic(path, up, front)
    raise DataError(path, "<file>", f"unsupported scene format {suffix!r} (expected .npz/.json or one of {GENERIC_SUFFIXES})")


def _load_ours(npz: Path, js: Path) -> Scene:
    """Read our .npz + .json pair."""
    for p in (npz, js):
        if not p.exists():
            raise DataError(p, "<file>", "no such file")
    doc = read_json(js)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise DataError(js, "format", f"expected {FORMAT!r}, got {doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}")
    try:
        with np.load(npz, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise DataError(npz, "<document>", f"not a readable .npz: {exc}") from exc
    for key in ("vertices", "faces", "face_material"):
        if key not in arrays:
            raise DataError(npz, key, "missing array")
    try:
        materials = [Material(**{**m, "color": tuple(m["color"]), "color2": None if m.get("color2") is None else tuple(m["color2"])})
                     for m in doc["materials"]]
    except (KeyError, TypeError) as exc:
        raise DataError(js, "materials", f"invalid material list: {exc}") from exc
    n_tex = int(doc.get("n_textures", 0))
    textures = []
    for k in range(n_tex):
        if f"texture_{k}" not in arrays:
            raise DataError(npz, f"texture_{k}", "missing array")
        textures.append(arrays[f"texture_{k}"])
    mesh = trimesh.Trimesh(vertices=arrays["vertices"], faces=arrays["faces"], process=False)
    try:
        return Scene(str(doc.get("scene_id", npz.stem)), mesh, arrays["face_material"], materials, doc.get("metadata", {}),
                     face_uv=arrays.get("face_uv"), textures=textures)
    except ValueError as exc:
        raise DataError(npz, "face_material", str(exc)) from exc


def stage_config_path(mesh: Path) -> Path:
    """Habitat's stage config beside a mesh: <stem>.stage_config.json."""
    return mesh.with_name(f"{mesh.stem}.stage_config.json")


def _axis(cfg: Path, doc: dict, key: str, default: list[float]) -> list[float]:
    """A 3-vector field of a stage config (default when absent), or DataError naming it."""
    value = doc.get(key, default)
    ok = isinstance(value, (list, tuple)) and len(value) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok or not any(value):
        raise DataError(cfg, key, f"expected 3 numbers (not all zero), got {value!r}")
    return [float(v) for v in value]


def read_stage_axes(cfg: Path) -> tuple[list[float], list[float]] | None:
    """(up, front) of a Habitat stage config file (front defaults to -z); None when it has no "up"."""
    doc = read_json(cfg)
    if not isinstance(doc, dict):
        raise DataError(cfg, "<document>", "expected a JSON object")
    if "up" not in doc:
        return None
    return _axis(cfg, doc, "up", [0.0, 1.0, 0.0]), _axis(cfg, doc, "front", [0.0, 0.0, -1.0])


def _stage_axes(path: Path) -> tuple[list[float], list[float]] | None:
    """(up, front) from a Habitat <stem>.stage_config.json next to the mesh, if there is one."""
    cfg = stage_config_path(path)
    return read_stage_axes(cfg) if cfg.exists() else None


def axes_rotation(up: Sequence[float], front: Sequence[float]) -> np.ndarray:
    """3x3 rotation taking the asset's up to +y and its front to -z (rows: right, up, back)."""
    u, f = np.asarray(up, float), np.asarray(front, float)
    u, f = u / np.linalg.norm(u), f / np.linalg.norm(f)
    if abs(float(u @ f)) > 1e-6:
        raise ValueError(f"up {list(up)} and front {list(front)} are not perpendicular")
    return np.stack([np.cross(f, u), u, -f])


def _image_array(image: Any) -> np.ndarray:
    """PIL image -> uint8 (H, W, 3)."""
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def _geometry_materials(geom: trimesh.Trimesh, textures: list[np.ndarray], tex_ids: dict[int, int]) -> tuple[list[Material], np.ndarray, np.ndarray | None]:
    """Materials of one geometry, the local material index of each face, and its face UVs (or None)."""
    visual = geom.visual
    n = len(geom.faces)
    if isinstance(visual, trimesh.visual.TextureVisuals):
        mat = visual.material
        image = getattr(mat, "baseColorTexture", None) if isinstance(mat, trimesh.visual.material.PBRMaterial) else getattr(mat, "image", None)
        if isinstance(mat, trimesh.visual.material.PBRMaterial):
            factor = np.asarray(mat.baseColorFactor if mat.baseColorFactor is not None else [255, 255, 255, 255], float)[:3] / 255.0
        else:
            factor = np.asarray(getattr(mat, "diffuse", [255, 255, 255, 255]), float)[:3] / 255.0
        name = str(getattr(mat, "name", None) or "material")
        if image is not None and visual.uv is not None and len(visual.uv) == len(geom.vertices):
            key = id(image)
            if key not in tex_ids:
                tex_ids[key] = len(textures)
                textures.append(np.clip(_image_array(image) * factor, 0, 255).astype(np.uint8))
            k = tex_ids[key]
            mean = tuple(float(c) for c in textures[k].reshape(-1, 3).mean(0) / 255.0)
            uv = np.asarray(visual.uv, np.float32)[np.asarray(geom.faces)]
            return [Material(name, mean, texture=k)], np.zeros(n, np.int32), uv  # type: ignore[arg-type]
        return [Material(name, tuple(float(c) for c in factor))], np.zeros(n, np.int32), None  # type: ignore[arg-type]
    colors = np.asarray(visual.face_colors, np.uint8)[:, :3] if n else np.zeros((0, 3), np.uint8)
    uniq, inverse = np.unique(colors, axis=0, return_inverse=True)
    mats = [Material(f"color_{r:02x}{g:02x}{b:02x}", (r / 255.0, g / 255.0, b / 255.0)) for r, g, b in uniq.tolist()]
    return mats, inverse.reshape(-1).astype(np.int32), None


def _load_generic(path: Path, up: Sequence[float] | None, front: Sequence[float] | None) -> Scene:
    """Read a mesh file with trimesh and flatten its scene graph into one Scene."""
    if not path.exists():
        raise DataError(path, "<file>", "no such file")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many exception types on bad files
        raise DataError(path, "<mesh>", f"cannot read mesh: {type(exc).__name__}: {exc}") from exc
    if isinstance(loaded, trimesh.Trimesh):
        items = [(np.eye(4), loaded)]
    elif isinstance(loaded, trimesh.Scene):
        items = []
        for node in loaded.graph.nodes_geometry:
            transform, gname = loaded.graph[node]
            geom = loaded.geometry.get(gname)
            if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
                items.append((np.asarray(transform, float), geom))
    else:
        items = []
    if not items:
        raise DataError(path, "<mesh>", "no triangle geometry in the file")
    if up is None and front is None:
        axes = _stage_axes(path)
        up, front = axes if axes is not None else ([0.0, 1.0, 0.0], [0.0, 0.0, -1.0])
    rot = axes_rotation(up if up is not None else [0.0, 1.0, 0.0], front if front is not None else [0.0, 0.0, -1.0])
    verts, faces, fmat, uvs, materials, textures = [], [], [], [], [], []
    tex_ids: dict[int, int] = {}
    mat_ids: dict[tuple, int] = {}
    offset = 0
    for transform, geom in items:
        v = trimesh.transform_points(np.asarray(geom.vertices, float), transform) @ rot.T
        mats, local, uv = _geometry_materials(geom, textures, tex_ids)
        remap = []
        for m in mats:
            key = (m.name, m.color, m.texture)
            if key not in mat_ids:
                mat_ids[key] = len(materials)
                materials.append(m)
            remap.append(mat_ids[key])
        verts.append(v)
        faces.append(np.asarray(geom.faces, np.int64) + offset)
        fmat.append(np.asarray(remap, np.int32)[local])
        uvs.append(uv if uv is not None else np.zeros((len(geom.faces), 3, 2), np.float32))
        offset += len(v)
    mesh = trimesh.Trimesh(vertices=np.concatenate(verts), faces=np.concatenate(faces), process=False)
    meta = {"source": str(path), "up": [float(x) for x in up], "front": [float(x) for x in front], "rooms": [], "doors": [], "objects": []}  # type: ignore[union-attr]
    return Scene(path.stem, mesh, np.concatenate(fmat), materials, meta,
                 face_uv=np.concatenate(uvs) if textures else None, textures=textures)


def scene_hash(scene: Scene) -> str:
    """sha256 of the vertex and face bytes (float64 / int64), for determinism checks."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(scene.mesh.vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(scene.mesh.faces, np.int64).tobytes())
    return h.hexdigest()

