"""Panorama renderer: batched Embree ray casting of a Scene into 12 pinhole RGB + depth views.

One `Renderer` per scene builds the Embree BVH once (embreex, used directly) and caches per-face
normals / material tables and per-resolution camera rays. `render_panorama` casts every ray of a
panorama in one call per resolution (one call in total when rgb_res == depth_res) and shades the hits
with vectorised numpy (no per-ray Python, float32, gathers from small tables):
- shade = ambient + headlight * |cos(face normal, ray)| + sun * max(0, cos(normal facing the camera, sun));
- colour = material colour blended towards color2 by the procedural pattern at the world hit point
  (texture.PatternTable, 16 levels), x shade: read from one uint8 lookup table indexed by
  (material, pattern level, shade level in 1/255 steps);
- textured materials (UV texture): texture colour at the barycentric-interpolated UV x shade.

Conventions (ARCHITECTURE.md): heading 0 faces -z, forward = (-sin h, 0, -cos h); view i faces world
heading `h - i * 2pi / n_views` (clockwise, view 0 straight ahead); image row 0 is the top, column 0
the left; depth is the distance along the optical axis (z-depth) in metres, clipped to max_depth,
misses = max_depth. Camera rays are built with a unit optical-axis component, so Embree's `tfar`
already is the z-depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import embreex.mesh_construction as embree_mesh
import embreex.rtcore_scene as embree_scene
import numpy as np

from vlnrepro.environment.texture import (
    PATTERN_LEVELS,
    PATTERN_TEXELS,
    PatternTable,
    TextureAtlas,
    dominant_axis,
    interpolate_uv,
    pattern_id,
    surface_coords,
    uv_frames,
)
from vlnrepro.scenes.scene import Scene

_F32 = np.float32
_V12 = np.dtype("V12")  # one float32 xyz row as an opaque item (fast gathers)
_V3 = np.dtype("V3")  # one RGB uint8 pixel as an opaque item
SHADE_LEVELS = 256  # quantisation of the shading factor in the colour lookup table


@dataclass(frozen=True)
class RenderConfig:
    """Image sizes, camera and shading parameters of the panorama renderer."""

    rgb_res: int = 224
    depth_res: int = 256
    hfov_deg: float = 90.0
    max_depth: float = 10.0
    n_views: int = 12
    ambient: float = 0.35  # shading = ambient + headlight * |cos(n, ray)| + sun * max(0, cos(n, sun))
    headlight: float = 0.40
    sun: float = 0.25
    sun_dir: tuple[float, float, float] = (0.3, 1.0, 0.2)  # towards the sun (y up)
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)  # RGB in [0, 1] of rays that hit nothing
    bilinear: bool = False  # texture filtering: nearest (False) or bilinear (True)

    def __post_init__(self) -> None:
        for name in ("rgb_res", "depth_res", "n_views"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"RenderConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"RenderConfig.hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if self.max_depth <= 0:
            raise ValueError(f"RenderConfig.max_depth must be > 0, got {self.max_depth}")
        if min(self.ambient, self.headlight, self.sun) < 0 or self.ambient + self.headlight + self.sun > 1 + 1e-6:
            raise ValueError("RenderConfig: ambient, headlight, sun must be >= 0 and sum to <= 1")
        if not all(0 <= c <= 1 for c in self.background):
            raise ValueError(f"RenderConfig.background must be in [0, 1], got {self.background}")

    @classmethod
    def from_env(cls, env_cfg: Any, **overrides: Any) -> "RenderConfig":
        """RenderConfig from a `vlnrepro.config.EnvConfig` (rgb/depth res, hfov, max depth, n_views)."""
        fields = {k: getattr(env_cfg, k) for k in ("rgb_res", "depth_res", "hfov_deg", "max_depth", "n_views")}
        fields.update(overrides)
        return cls(**fields)


def camera_rays(res: int, hfov_deg: float) -> np.ndarray:
    """(res*res, 3) float32 camera-frame rays (x right, y up, z = -1 forward), row-major from the top-left."""
    half = math.tan(math.radians(hfov_deg) / 2)
    s = ((np.arange(res, dtype=np.float64) + 0.5) / res * 2 - 1) * half
    x = np.tile(s, res)
    y = np.repeat(-s, res)
    return np.stack([x, y, -np.ones_like(x)], axis=1).astype(_F32)


def yaw_matrix(heading: float) -> np.ndarray:
    """(3, 3) rotation about +y by `heading` (maps (0, 0, -1) to (-sin h, 0, -cos h))."""
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class _Rays:
    """Cached rays of one resolution for views 0..n-1 at heading 0: columns x, y, z and 1/|ray|."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    inv_norm: np.ndarray
    n: int


class Renderer:
    """Ray-casting renderer of one Scene (Embree BVH built once; see module docstring)."""

    def __init__(self, scene: Scene, cfg: RenderConfig = RenderConfig()):
        """Build the Embree scene and the per-face shading tables of `scene`."""
        self.scene = scene
        self.cfg = cfg
        mesh = scene.mesh
        vertices = np.ascontiguousarray(mesh.vertices, dtype=_F32)
        faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
        if len(faces) == 0:
            raise ValueError(f"scene {scene.scene_id}: mesh has no faces to render")
        self._embree = embree_scene.EmbreeScene()
        embree_mesh.TriangleMesh(self._embree, vertices, faces)
        self._build_tables(scene)
        self._rays: dict[int, _Rays] = {}

    # ---------------------------------------------------------------- tables
    def _build_tables(self, scene: Scene) -> None:
        """Per-face normal / material-id tables and small per-material colour tables.

        Every table has one extra sentinel row at the end, which prim id -1 (a miss) indexes: normal 0
        (so shading = ambient) and the background "material".
        """
        cfg = self.cfg
        n_faces = len(scene.mesh.faces)
        normals = np.asarray(scene.mesh.face_normals, dtype=np.float64)
        sun = np.asarray(cfg.sun_dir, np.float64)
        sun = sun / np.linalg.norm(sun)
        mats = scene.materials
        n_mats = len(mats)
        kinds = np.array([pattern_id(m.pattern) for m in mats], np.int8)
        color = np.array([m.color for m in mats], np.float64).reshape(-1, 3)
        color2 = np.array([m.color2 if m.color2 is not None else m.color for m in mats], np.float64).reshape(-1, 3)
        inv_scale = np.array([1.0 / m.pattern_scale if m.pattern_scale > 0 else 0.0 for m in mats], np.float64)
        tex = np.array([m.texture for m in mats], np.int64)
        textured = (tex >= 0) & (scene.face_uv is not None)
        if textured.any() and tex[textured].max() >= len(scene.textures):
            raise ValueError(f"scene {scene.scene_id}: a material references texture {tex.max()}, scene has {len(scene.textures)}")
        kinds = np.where(textured, 0, kinds).astype(np.int8)  # textured materials sample their texture instead

        # per face: nx, ny, nz, n.sun (16-byte rows gather fast), material id, dominant normal axis
        self._face = np.zeros((n_faces + 1, 4), _F32)
        self._face[:-1, :3] = normals
        self._face[:-1, 3] = np.einsum("fj,j->f", normals, sun)  # no BLAS: its idle threads would spin
        self._face_mat = np.full(n_faces + 1, n_mats, np.int16 if n_mats < 2**15 - 1 else np.int32)
        self._face_mat[:-1] = scene.face_material
        self._axis = np.zeros(n_faces + 1, np.int8)
        self._axis[:-1] = dominant_axis(normals)
        # per material (+ background row): colours x 255, the pattern kind and frequency
        self._color = np.zeros((n_mats + 1, 3), _F32)
        self._color[:-1] = color * 255.0
        self._kind = np.append(kinds, 0).astype(np.int8)
        self._inv_scale = np.append(inv_scale, 0.0).astype(_F32)
        self._patterned = self._kind != 0
        self._has_patterns = bool(self._patterned.any())
        self._patterns = PatternTable()
        self._texel_scale = (self._inv_scale * PATTERN_TEXELS).astype(_F32)  # world metres -> pattern texels
        self._pattern_offset = np.take(self._patterns.offsets, self._kind).astype(np.int32)
        self._lut, self._lut_base = self._color_lut(color, color2, np.asarray(cfg.background, np.float64))
        self._tex = np.append(np.where(textured, tex, -1), -1).astype(np.int32)
        self._atlas = TextureAtlas(scene.textures) if textured.any() else None
        self._uv_frames = None
        if self._atlas is not None and scene.face_uv is not None:
            self._uv_frames = np.zeros((n_faces + 1, 8), _F32)
            self._uv_frames[:-1] = uv_frames(scene.face_uv)

    def _color_lut(self, color: np.ndarray, color2: np.ndarray, background: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """3-byte RGB lookup table of every (material, pattern level, shade level) and each material's first row.

        Row base[m] + l * K + k = round(255 * (color + l / (L-1) * (color2 - color)) * k / (K-1)), with
        L = PATTERN_LEVELS levels for patterned materials and 1 for plain ones (K = SHADE_LEVELS); the
        extra material M is the background (the same colour at every shade level).
        """
        k = np.arange(SHADE_LEVELS) / (SHADE_LEVELS - 1)
        blocks, base, start = [], [], 0
        for m in range(len(color)):
            levels = PATTERN_LEVELS if self._patterned[m] else 1
            w = np.arange(levels) / max(levels - 1, 1)
            albedo = color[m] + w[:, None] * (color2[m] - color[m])  # (L, 3)
            blocks.append((albedo[:, None, :] * k[None, :, None]).reshape(-1, 3))
            base.append(start)
            start += levels * SHADE_LEVELS
        blocks.append(np.broadcast_to(background, (SHADE_LEVELS, 3)))
        base.append(start)
        lut8 = np.clip(np.round(np.concatenate(blocks) * 255.0), 0, 255).astype(np.uint8)
        return np.ascontiguousarray(lut8).view(_V3).reshape(-1), np.array(base, np.int32)

    # ----------------------------------------------------------------- rays
    def _view_rays(self, res: int) -> _Rays:
        """Cached rays of all views at one resolution, relative to heading 0 (view i turned right by i*30 deg)."""
        rays = self._rays.get(res)
        if rays is None:
            cam = camera_rays(res, self.cfg.hfov_deg).astype(np.float64)
            views = [np.einsum("ij,nj->ni", yaw_matrix(-2 * math.pi * i / self.cfg.n_views), cam) for i in range(self.cfg.n_views)]
            d = np.concatenate(views)
            inv = (1.0 / np.linalg.norm(d, axis=1)).astype(_F32)
            d = d.astype(_F32)
            rays = _Rays(np.ascontiguousarray(d[:, 0]), np.ascontiguousarray(d[:, 1]), np.ascontiguousarray(d[:, 2]), inv, len(d))
            self._rays[res] = rays
        return rays

    @staticmethod
    def _rotate(rays: _Rays, heading: float, count: int) -> np.ndarray:
        """(count, 3) contiguous float32 world directions of the first `count` cached rays turned by heading."""
        c, s = _F32(math.cos(heading)), _F32(math.sin(heading))
        out = np.empty((count, 3), _F32)
        x, z = rays.x[:count], rays.z[:count]
        np.multiply(x, c, out=out[:, 0])
        out[:, 0] += z * s
        out[:, 1] = rays.y[:count]
        np.multiply(z, c, out=out[:, 2])
        out[:, 2] -= x * s
        return out

    def _cast(self, origin: np.ndarray, dirs: np.ndarray, max_dist: float | None) -> dict[str, np.ndarray]:
        """One Embree cast from a single origin; rays beyond max_dist (if given) report a miss at max_dist."""
        origins = np.broadcast_to(origin.astype(_F32), dirs.shape)
        if max_dist is None:
            return self._embree.run(origins, dirs, output=1)
        # embreex writes the hit distances into `dists` and returns it as "tfar": a fresh array each call
        return self._embree.run(origins, dirs, dists=np.full(len(dirs), max_dist, _F32), output=1)

    # -------------------------------------------------------------- shading
    def _shade(self, origin: np.ndarray, dirs: np.ndarray, inv_norm: np.ndarray, hit: dict[str, np.ndarray]) -> np.ndarray:
        """(N, 3) uint8 colours of the hits of rays `dirs` (unit optical-axis component) from `origin`.

        Colour = lookup table row of (material, pattern level, shade level) (see `_color_lut`); textured hits
        are then recomputed exactly as texture colour x shade.
        """
        cfg = self.cfg
        prim = hit["primID"]
        g = np.take(self._face, prim, axis=0)  # (N, 4): normal, n.sun
        nd = g[:, 0] * dirs[:, 0]
        nd += g[:, 1] * dirs[:, 1]
        nd += g[:, 2] * dirs[:, 2]
        shade = np.abs(nd)
        shade *= inv_norm
        shade *= _F32(cfg.headlight)
        sun = np.copysign(g[:, 3], -nd)  # face the normal towards the camera
        np.maximum(sun, 0, out=sun)
        sun *= _F32(cfg.sun)
        shade += sun
        shade += _F32(cfg.ambient)
        mat = np.take(self._face_mat, prim)
        row = np.take(self._lut_base, mat)
        if self._has_patterns:
            self._add_pattern_levels(row, origin, dirs, prim, mat, hit["tfar"])
        level = shade * _F32(SHADE_LEVELS - 1)
        level += _F32(0.5)
        q = level.astype(np.int32)
        np.minimum(q, SHADE_LEVELS - 1, out=q)
        row += q
        rgb = np.take(self._lut, row).view(np.uint8).reshape(-1, 3)
        if self._atlas is not None:
            self._apply_textures(rgb, prim, mat, shade, hit)
        return rgb

    def _add_pattern_levels(
        self, row: np.ndarray, origin: np.ndarray, dirs: np.ndarray, prim: np.ndarray, mat: np.ndarray, t: np.ndarray
    ) -> None:
        """In place: move each patterned hit's lookup-table row to the pattern level at its hit point."""
        idx = np.flatnonzero(np.take(self._patterned, mat))
        if len(idx) == 0:
            return
        mm = np.take(mat, idx)
        ts = np.take(t, idx)
        scale = np.take(self._texel_scale, mm)
        d = np.take(dirs.view(_V12).reshape(-1), idx).view(_F32).reshape(-1, 3)  # 12-byte rows: memcpy path
        x = ts * d[:, 0]
        x += _F32(origin[0])
        x *= scale
        y = ts * d[:, 1]
        y += _F32(origin[1])
        y *= scale
        z = ts * d[:, 2]
        z += _F32(origin[2])
        z *= scale
        a, b = surface_coords(x, y, z, np.take(self._axis, np.take(prim, idx)))
        levels = self._patterns.lookup_texels(np.take(self._pattern_offset, mm), a, b)
        levels *= np.int32(SHADE_LEVELS)
        row[idx] += levels

    def _apply_textures(
        self, rgb: np.ndarray, prim: np.ndarray, mat: np.ndarray, shade: np.ndarray, hit: dict[str, np.ndarray]
    ) -> None:
        """In place on (N, 3) uint8: textured hits get texture colour x shade.

        The texture replaces the material colour (`load_scene` bakes glTF's base-colour factor into the
        texture and stores the texture's mean colour as Material.color, a fallback only).
        """
        tex_all = np.take(self._tex, mat)
        it = np.flatnonzero(tex_all >= 0)
        if len(it) == 0 or self._uv_frames is None or self._atlas is None:
            return
        frames = np.take(self._uv_frames, np.take(prim, it), axis=0)
        u, v = interpolate_uv(frames, np.take(hit["u"], it), np.take(hit["v"], it))
        col = self._atlas.sample(np.take(tex_all, it), u, v, bilinear=self.cfg.bilinear)
        col *= (np.take(shade, it) * _F32(255.0))[:, None]
        col += _F32(0.5)
        np.clip(col, 0, 255, out=col)
        rgb.view(_V3).reshape(-1)[it] = col.astype(np.uint8).view(_V3).reshape(-1)

    # ----------------------------------------------------------------- API
    def camera_position(self, position: np.ndarray, camera_height: float) -> np.ndarray:
        """(3,) float64 camera centre: the agent's floor position raised by camera_height."""
        pos = np.asarray(position, dtype=np.float64).reshape(-1)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"position must be a finite (3,) array, got {position!r}")
        return pos + np.array([0.0, float(camera_height), 0.0])

    def render_panorama(self, position: np.ndarray, heading: float, camera_height: float = 1.25) -> dict[str, np.ndarray]:
        """{"rgb": (n_views, R, R, 3) uint8, "depth": (n_views, D, D) float32} of the panorama at a pose."""
        cfg = self.cfg
        return self._render(self.camera_position(position, camera_height), float(heading), cfg.n_views, cfg.rgb_res, cfg.depth_res)

    def render_view(self, position: np.ndarray, heading: float, camera_height: float = 1.25, res: int | None = None) -> dict[str, np.ndarray]:
        """{"rgb": (res, res, 3) uint8, "depth": (res, res) float32} of the single view facing `heading`."""
        res = int(res if res is not None else self.cfg.rgb_res)
        if res < 1:
            raise ValueError(f"render_view: res must be >= 1, got {res}")
        out = self._render(self.camera_position(position, camera_height), float(heading), 1, res, res)
        return {"rgb": out["rgb"][0], "depth": out["depth"][0]}

    def _render(self, origin: np.ndarray, heading: float, n_views: int, rgb_res: int, depth_res: int) -> dict[str, np.ndarray]:
        """Render the first n_views views: one cast when both resolutions agree, else one per resolution."""
        cfg = self.cfg
        rays = self._view_rays(rgb_res)
        n_rgb = n_views * rgb_res * rgb_res
        dirs = self._rotate(rays, heading, n_rgb)
        hit = self._cast(origin, dirs, None)
        rgb = self._shade(origin, dirs, rays.inv_norm[:n_rgb], hit).reshape(n_views, rgb_res, rgb_res, 3)
        if depth_res == rgb_res:
            depth = np.minimum(hit["tfar"], _F32(cfg.max_depth))
        else:
            drays = self._view_rays(depth_res)
            n_d = n_views * depth_res * depth_res
            depth = self._cast(origin, self._rotate(drays, heading, n_d), cfg.max_depth)["tfar"]
        return {"rgb": rgb, "depth": depth.reshape(n_views, depth_res, depth_res)}

    def ray_cast(self, origins: np.ndarray, directions: np.ndarray, max_dist: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(tfar (N,) float32 in units of |direction|, inf on a miss; prim_id (N,) int32, -1 on a miss)."""
        o = np.ascontiguousarray(np.asarray(origins, _F32).reshape(-1, 3))
        d = np.ascontiguousarray(np.asarray(directions, _F32).reshape(-1, 3))
        if len(o) == 1 and len(d) > 1:
            o = np.broadcast_to(o[0], d.shape)
        if o.shape != d.shape:
            raise ValueError(f"ray_cast: origins {o.shape} and directions {d.shape} differ")
        if len(d) == 0:
            return np.zeros(0, _F32), np.zeros(0, np.int32)
        if max_dist is None:
            hit = self._embree.run(o, d, output=1)
        else:
            hit = self._embree.run(o, d, dists=np.full(len(d), max_dist, _F32), output=1)
        prim = hit["primID"].astype(np.int32, copy=False)
        tfar = np.where(prim >= 0, hit["tfar"], np.float32(np.inf)).astype(_F32, copy=False)
        return tfar, prim
