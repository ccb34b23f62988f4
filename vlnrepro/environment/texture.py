"""Surface appearance lookups: procedural 2-D patterns at world hit points and UV texture sampling.

Everything here is vectorised numpy on float32 arrays (one value per ray) and deterministic.

Patterns are evaluated in a 2-D surface frame `(a, b)`: the two world coordinates orthogonal to the
dominant axis of the face normal (normal along x -> (z, y); along y -> (x, z); along z -> (x, y)),
divided by the material's `pattern_scale` (metres per pattern period). A pattern returns a blend weight
`p` in [0, 1]: the surface colour is `color + p * (color2 - color)`.

Texture coordinates follow trimesh's (OpenGL) convention: u to the right, v = 0 at the BOTTOM row of
the image; coordinates outside [0, 1) repeat (glTF's default wrap mode).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

PATTERNS = ("plain", "checker", "stripes", "noise", "wood", "tiles")
PATTERN_IDS = {name: i for i, name in enumerate(PATTERNS)}

_TILE_GROUT = np.float32(0.06)  # grout line width, fraction of a tile period
PATTERN_TILE = 4  # every pattern repeats after this many periods in a and in b
PATTERN_TEXELS = 64  # samples per period in the precomputed pattern table (nearest lookup)
PATTERN_LEVELS = 16  # quantisation of the blend weight in the pattern table


def dominant_axis(normals: np.ndarray) -> np.ndarray:
    """(F,) int8 index (0=x, 1=y, 2=z) of the largest absolute component of each normal."""
    return np.argmax(np.abs(np.asarray(normals)), axis=1).astype(np.int8)


def surface_coords(x: np.ndarray, y: np.ndarray, z: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2-D surface coordinates (a, b) of world points given the dominant normal axis of their face."""
    a = np.where(axis == 0, z, x)
    b = np.where(axis == 1, z, y)
    return a, b


def _hash2(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer lattice point (i, j) (uint32 mixing)."""
    h = i.astype(np.int64).astype(np.uint32) * np.uint32(0x8DA6B343) ^ j.astype(np.int64).astype(np.uint32) * np.uint32(0xD8163841)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _value_noise(a: np.ndarray, b: np.ndarray, period: int) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1) with unit lattice spacing, periodic with `period` cells."""
    ia, ib = np.floor(a), np.floor(b)
    fa, fb = a - ia, b - ib
    fa = fa * fa * (3 - 2 * fa)
    fb = fb * fb * (3 - 2 * fb)
    wrap = lambda i: i - period * np.floor(i / period)  # noqa: E731
    ia0, ib0, ia1, ib1 = wrap(ia), wrap(ib), wrap(ia + 1), wrap(ib + 1)
    v00, v10 = _hash2(ia0, ib0), _hash2(ia1, ib0)
    v01, v11 = _hash2(ia0, ib1), _hash2(ia1, ib1)
    top = v00 + (v10 - v00) * fa
    bot = v01 + (v11 - v01) * fa
    return top + (bot - top) * fb


def checker(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Checkerboard: one period holds 2 x 2 squares."""
    s = np.floor(2 * a) + np.floor(2 * b)
    return s - 2 * np.floor(s * np.float32(0.5))


def stripes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Stripes varying along a (vertical stripes on walls): half a period each colour."""
    s = np.floor(2 * a)
    return s - 2 * np.floor(s * np.float32(0.5))


def tiles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Square tiles of one period with thin grout lines in color2."""
    fa, fb = a - np.floor(a), b - np.floor(b)
    return ((fa < _TILE_GROUT) | (fb < _TILE_GROUT)).astype(np.float32)


def wood(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planks one period wide along b with a wavy grain along a and a dark seam between planks.

    Periodic with PATTERN_TILE periods in a and b (the plank offsets repeat every PATTERN_TILE planks).
    """
    plank = np.floor(b)
    k = plank - PATTERN_TILE * np.floor(plank / PATTERN_TILE)
    a2 = a + PATTERN_TILE * _hash2(k, k + 7)
    fb = b - plank
    grain = np.sin(np.float32(2 * np.pi) * (5 * fb + np.float32(0.4) * np.sin(np.float32(2 * np.pi / PATTERN_TILE) * a2)))
    p = np.float32(0.35) + np.float32(0.3) * grain + np.float32(0.25) * _hash2(k + 3, k)
    return np.where((fb < 0.03) | (fb > 0.97), np.float32(1.0), p).astype(np.float32)


def noise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two octaves of smooth value noise (lattice 1/4 and 1/8 of a period), periodic with PATTERN_TILE."""
    p1 = _value_noise(4 * a, 4 * b, 4 * PATTERN_TILE)
    p2 = _value_noise(8 * a + 17, 8 * b + 31, 8 * PATTERN_TILE)
    return (np.float32(0.65) * p1 + np.float32(0.35) * p2).astype(np.float32)


PATTERN_FUNCS: dict[int, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    PATTERN_IDS["checker"]: checker,
    PATTERN_IDS["stripes"]: stripes,
    PATTERN_IDS["noise"]: noise,
    PATTERN_IDS["wood"]: wood,
    PATTERN_IDS["tiles"]: tiles,
}


def pattern_id(name: str) -> int:
    """Integer kind of a pattern name; raises ValueError naming the allowed patterns."""
    if name not in PATTERN_IDS:
        raise ValueError(f"unknown pattern {name!r}; allowed: {', '.join(PATTERNS)}")
    return PATTERN_IDS[name]


def evaluate_patterns(kind: np.ndarray, a: np.ndarray, b: np.ndarray, kinds: Sequence[int] | None = None) -> np.ndarray:
    """Exact blend weight p in [0, 1] per point, evaluating each pattern kind on its own subset.

    `kinds` lists the pattern kinds that may occur (default: those in `kind`); passing it saves a sort.
    """
    kinds = [int(k) for k in (np.unique(kind) if kinds is None else kinds) if int(k) in PATTERN_FUNCS]
    p = np.zeros(len(kind), np.float32)
    for k in kinds:
        m = kind == k
        if m.any():
            p[m] = PATTERN_FUNCS[k](a[m], b[m])
    return p


class PatternTable:
    """All patterns sampled once over one tile (PATTERN_TILE periods, PATTERN_TEXELS per period).

    `lookup` is the fast per-ray path: a nearest-texel fetch (texel = pattern_scale / PATTERN_TEXELS)
    of the blend weight quantised to PATTERN_LEVELS levels, the same for every pattern kind, so mixed
    kinds need no per-kind masks.
    """

    def __init__(self) -> None:
        """Evaluate every pattern at the texel centres of one tile."""
        self.side = PATTERN_TILE * PATTERN_TEXELS
        if self.side & (self.side - 1):
            raise ValueError(f"PATTERN_TILE * PATTERN_TEXELS must be a power of two, got {self.side}")
        c = ((np.arange(self.side, dtype=np.float64) + 0.5) / PATTERN_TEXELS).astype(np.float32)
        a = np.tile(c, self.side)
        b = np.repeat(c, self.side)
        rows = [np.zeros(self.side * self.side, np.float32)]
        rows += [PATTERN_FUNCS[k](a, b).astype(np.float32) for k in range(1, len(PATTERNS))]
        self.table = np.round(np.concatenate(rows) * (PATTERN_LEVELS - 1)).astype(np.int32)
        self.offsets = (np.arange(len(PATTERNS)) * self.side * self.side).astype(np.int32)  # row 0: plain = 0

    def lookup(self, kind: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(N,) int32 blend level in 0..PATTERN_LEVELS-1 of pattern `kind[i]` at (a, b) in periods."""
        ta = a * np.float32(PATTERN_TEXELS)
        tb = b * np.float32(PATTERN_TEXELS)
        return self.lookup_texels(np.take(self.offsets, kind), ta, tb)

    def lookup_texels(self, offset: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
        """Blend levels at texel coordinates (ta, tb) (periods x PATTERN_TEXELS) of the patterns at `offset`."""
        mask = np.int32(self.side - 1)
        ia = np.floor(ta).astype(np.int32)
        ia &= mask
        ib = np.floor(tb).astype(np.int32)
        ib &= mask
        ib *= np.int32(self.side)
        ib += ia
        ib += offset
        return np.take(self.table, ib)


def uv_frames(face_uv: np.ndarray) -> np.ndarray:
    """(F, 8) float32 rows [u0, v0, u1-u0, v1-v0, u2-u0, v2-v0, 0, 0] of per-corner face UVs (F, 3, 2)."""
    uv = np.asarray(face_uv, np.float32)
    out = np.zeros((len(uv), 8), np.float32)
    out[:, 0:2] = uv[:, 0]
    out[:, 2:4] = uv[:, 1] - uv[:, 0]
    out[:, 4:6] = uv[:, 2] - uv[:, 0]
    return out


def interpolate_uv(frames: np.ndarray, bu: np.ndarray, bv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) at barycentric (bu, bv) of faces with `uv_frames` rows (Embree: weights 1-bu-bv, bu, bv)."""
    u = frames[:, 2] * bu
    u += frames[:, 4] * bv
    u += frames[:, 0]
    v = frames[:, 3] * bu
    v += frames[:, 5] * bv
    v += frames[:, 1]
    return u, v


class TextureAtlas:
    """All textures of a scene in one flat pixel array, sampled per ray by (texture id, u, v)."""

    def __init__(self, textures: Sequence[np.ndarray]):
        """Pack (H, W, 3|4) uint8 images (alpha dropped; greyscale expanded) into one flat RGB array."""
        imgs = [self._as_rgb(t, i) for i, t in enumerate(textures)]
        self.heights = np.array([im.shape[0] for im in imgs], np.int32)
        self.widths = np.array([im.shape[1] for im in imgs], np.int32)
        sizes = self.heights.astype(np.int64) * self.widths
        if sizes.sum() >= 2**31:
            raise ValueError(f"textures: {int(sizes.sum())} pixels in all, at most 2**31 - 1 supported")
        self.offsets = (np.cumsum(sizes) - sizes).astype(np.int32)
        pixels = np.concatenate([im.reshape(-1, 3) for im in imgs]) if imgs else np.zeros((0, 3), np.uint8)
        self.pixels = np.ascontiguousarray(pixels).view(np.dtype("V3")).reshape(-1)  # 3-byte items: fast gathers

    @staticmethod
    def _as_rgb(img: np.ndarray, index: int) -> np.ndarray:
        """(H, W, 3) uint8 view of a texture image, raising ValueError on an unusable shape or dtype."""
        img = np.asarray(img)
        if img.dtype != np.uint8:
            raise ValueError(f"texture {index}: dtype {img.dtype}, expected uint8")
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] not in (3, 4) or img.shape[0] == 0 or img.shape[1] == 0:
            raise ValueError(f"texture {index}: shape {img.shape}, expected (H, W, 3) or (H, W, 4)")
        return np.ascontiguousarray(img[:, :, :3])

    def __len__(self) -> int:
        """Number of textures."""
        return len(self.heights)

    @staticmethod
    def _texel(coord: np.ndarray, size: np.ndarray) -> np.ndarray:
        """Integer texel index of a texel-space coordinate, wrapped into [0, size) (repeat)."""
        i = np.floor(coord).astype(np.int32)
        i %= size
        return i

    def sample_uint8(self, tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(N, 3) uint8 nearest texels of texture `tex[i]` at (u[i], v[i]) (repeat wrap, v = 0 at the bottom)."""
        w, h = np.take(self.widths, tex), np.take(self.heights, tex)
        x = self._texel(u * w, w)
        y = self._texel((1 - v) * h, h)
        y *= w
        y += x
        y += np.take(self.offsets, tex)
        return np.take(self.pixels, y).view(np.uint8).reshape(-1, 3)

    def sample(self, tex: np.ndarray, u: np.ndarray, v: np.ndarray, bilinear: bool = False) -> np.ndarray:
        """(N, 3) float32 colours in [0, 1] of texture `tex[i]` at (u[i], v[i]), nearest or bilinear."""
        tex = np.asarray(tex, np.int32)
        u, v = np.asarray(u, np.float32), np.asarray(v, np.float32)
        if not bilinear:
            return self.sample_uint8(tex, u, v).astype(np.float32) * np.float32(1 / 255)
        w, h, off = np.take(self.widths, tex), np.take(self.heights, tex), np.take(self.offsets, tex)
        fx = u * w - np.float32(0.5)
        fy = (1 - v) * h - np.float32(0.5)
        x0, y0 = np.floor(fx), np.floor(fy)
        tx, ty = (fx - x0)[:, None], (fy - y0)[:, None]
        xs = [self._texel(x0, w), self._texel(x0 + 1, w)]
        ys = [self._texel(y0, h) * w + off, self._texel(y0 + 1, h) * w + off]
        c = [[np.take(self.pixels, yy + xx).view(np.uint8).reshape(-1, 3).astype(np.float32) for xx in xs] for yy in ys]
        top = c[0][0] + (c[0][1] - c[0][0]) * tx
        bot = c[1][0] + (c[1][1] - c[1][0]) * tx
        return (top + (bot - top) * ty) * np.float32(1 / 255)
