"""Panorama features: batched frozen-encoder extraction of the 12 views and a deterministic on-disk + LRU cache."""

from __future__ import annotations

import hashlib
import re
import zipfile
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from vlnrepro.encoders.depth import DepthEncoder, config_to_dict
from vlnrepro.encoders.rgb import RGBEncoder, state_dict_digest
from vlnrepro.io_utils import atomic_save_npz

Features = dict[str, np.ndarray]
FEATURES_BEHAVIOUR = 1  # panorama rendering (environment.renderer) + feature extraction: bump when features change
_SAFE = re.compile(r"^[A-Za-z0-9_.\-]+$")


class PanoramaEncoder:
    """Frozen RGB + depth encoders applied to whole panoramas -> {"rgb": (12, Drgb), "depth": (12, Ddepth)} float32."""

    def __init__(self, rgb_encoder: RGBEncoder, depth_encoder: DepthEncoder):
        self.rgb = rgb_encoder.eval()
        self.depth = depth_encoder.eval()
        for p in self.depth.parameters():
            p.requires_grad_(False)
        depth_id = f"{config_to_dict(self.depth.config)}|{state_dict_digest(self.depth)}"
        self.version = hashlib.sha256(f"{self.rgb.version}|{depth_id}".encode()).hexdigest()[:16]

    @property
    def dims(self) -> dict[str, int]:
        """Feature size per view of each modality."""
        return {"rgb": self.rgb.feature_dim, "depth": self.depth.feature_dim}

    @torch.no_grad()
    def encode_views(self, rgb: np.ndarray, depth: np.ndarray) -> Features:
        """Encode stacked views: rgb (N, H, W, 3) uint8, depth (N, H, W) metres -> (N, D) float32 each."""
        if len(rgb) != len(depth):
            raise ValueError(f"PanoramaEncoder: {len(rgb)} RGB views but {len(depth)} depth views")
        return {
            "rgb": self.rgb(rgb).numpy().astype(np.float32, copy=False),
            "depth": self.depth(depth).numpy().astype(np.float32, copy=False),
        }

    def encode(self, panorama: Mapping[str, np.ndarray]) -> Features:
        """One panorama {"rgb": (12,H,W,3), "depth": (12,H,W)} -> features of its 12 views."""
        return self.encode_views(np.asarray(panorama["rgb"]), np.asarray(panorama["depth"]))

    def encode_batch(self, panoramas: Sequence[Mapping[str, np.ndarray]]) -> list[Features]:
        """Several panoramas in one batched forward pass; one features dict per panorama."""
        if not panoramas:
            return []
        counts = [len(p["rgb"]) for p in panoramas]
        out = self.encode_views(np.concatenate([p["rgb"] for p in panoramas]), np.concatenate([p["depth"] for p in panoramas]))
        bounds = np.cumsum([0] + counts)
        return [{k: v[a:b] for k, v in out.items()} for a, b in zip(bounds[:-1], bounds[1:])]


def quantize_pose(position: Sequence[float], heading: float) -> tuple[tuple[int, int, int], int]:
    """Position to integer centimetres, heading to integer tenths of a degree in [0, 3600)."""
    p = np.asarray(position, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(p)) or not np.isfinite(heading):
        raise ValueError(f"quantize_pose: non-finite pose {p.tolist()}, {heading}")
    q = tuple(int(v) for v in np.rint(p * 100.0))
    h = int(np.rint(np.degrees(heading) * 10.0)) % 3600
    return q, h  # type: ignore[return-value]


def dequantize_pose(qpos: tuple[int, int, int], qheading: int) -> tuple[np.ndarray, float]:
    """Inverse of quantize_pose (the pose features are computed at)."""
    return np.asarray(qpos, dtype=np.float64) / 100.0, float(np.radians(qheading / 10.0))


def features_checksum(key: str, features: Mapping[str, np.ndarray]) -> str:
    """sha256 over the entry key and every array's name, dtype, shape and bytes."""
    h = hashlib.sha256(key.encode())
    for name in sorted(features):
        a = np.ascontiguousarray(features[name])
        h.update(f"|{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class FeatureCache:
    """Deterministic feature cache: one checksummed .npz per (scene, quantized pose, resolution, camera, encoder), plus an LRU.

    Entries live at cache_dir/<encoder_version>/<scene_id>/<x>_<y>_<z>_<h>_<context>.npz. A missing, unreadable
    or checksum-failing entry is (re)computed with compute_fn at the quantized pose and rewritten atomically.
    """

    def __init__(
        self,
        cache_dir: str | Path,
        encoder_version: str,
        resolution: tuple[int, int] = (0, 0),
        camera_height: float = 0.0,
        memory_items: int = 2048,
    ):
        if not _SAFE.match(encoder_version):
            raise ValueError(f"FeatureCache: encoder_version {encoder_version!r} must be a plain file name")
        self.root = Path(cache_dir) / encoder_version
        self.encoder_version = encoder_version
        self.context = f"r{int(resolution[0])}_d{int(resolution[1])}_c{int(round(camera_height * 100))}"
        self.memory_items = memory_items
        self._lru: OrderedDict[str, Features] = OrderedDict()
        self.stats = {"memory_hits": 0, "disk_hits": 0, "misses": 0, "corrupt": 0}

    def key(self, scene_id: str, position: Sequence[float], heading: float) -> str:
        """The entry key (also its file stem) of a pose."""
        if not _SAFE.match(scene_id):
            raise ValueError(f"FeatureCache: scene id {scene_id!r} must be a plain file name")
        (x, y, z), h = quantize_pose(position, heading)
        return f"{scene_id}/{x}_{y}_{z}_{h}_{self.context}"

    def path(self, key: str) -> Path:
        """File of an entry."""
        return self.root / f"{key}.npz"

    def _remember(self, key: str, features: Features) -> Features:
        """Insert into the LRU (arrays made read-only) and evict the oldest beyond memory_items."""
        for a in features.values():
            a.setflags(write=False)
        self._lru[key] = features
        self._lru.move_to_end(key)
        while len(self._lru) > self.memory_items:
            self._lru.popitem(last=False)
        return features

    def _read(self, key: str) -> Features | None:
        """Load and verify an entry from disk; None if absent; None (counted corrupt) if unreadable or mismatched."""
        path = self.path(key)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            stored_key = str(arrays.pop("__key__"))
            stored_sum = str(arrays.pop("__sha256__"))
            if stored_key != key or stored_sum != features_checksum(key, arrays):
                raise ValueError("checksum mismatch")
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            self.stats["corrupt"] += 1
            return None
        return arrays

    def _write(self, key: str, features: Features) -> None:
        """Atomically write an entry with its key and checksum."""
        arrays = {k: np.ascontiguousarray(v) for k, v in features.items()}
        bad = [k for k in arrays if k.startswith("__")]
        if bad:
            raise ValueError(f"FeatureCache: feature names {bad} are reserved")
        atomic_save_npz(self.path(key), __key__=np.array(key), __sha256__=np.array(features_checksum(key, arrays)), **arrays)

    def get_or_compute(
        self,
        scene_id: str,
        position: Sequence[float],
        heading: float,
        compute_fn: Callable[[np.ndarray, float], Mapping[str, np.ndarray]],
    ) -> Features:
        """Cached features of a pose; on a miss compute_fn(quantized_position, quantized_heading) fills the entry."""
        key = self.key(scene_id, position, heading)
        if key in self._lru:
            self.stats["memory_hits"] += 1
            self._lru.move_to_end(key)
            return self._lru[key]
        found = self._read(key)
        if found is not None:
            self.stats["disk_hits"] += 1
            return self._remember(key, found)
        self.stats["misses"] += 1
        qpos, qh = quantize_pose(position, heading)
        computed = {k: np.array(v) for k, v in compute_fn(*dequantize_pose(qpos, qh)).items()}
        self._write(key, computed)
        return self._remember(key, computed)


class UncachedFeatureCache(FeatureCache):
    """A FeatureCache that renders and encodes every pose: nothing read from or written to disk, nothing remembered
    (memory_items=0), so each request takes the miss path (exact-inference timing)."""

    def __init__(self, encoder_version: str):
        super().__init__("unused", encoder_version, memory_items=0)

    def _read(self, key: str) -> None:
        """Never a disk hit."""
        return None

    def _write(self, key: str, features: Features) -> None:
        """Nothing written."""
        return None


def cached_panorama_features(
    cache: FeatureCache,
    encoder: PanoramaEncoder,
    render_fn: Callable[[np.ndarray, float], Mapping[str, np.ndarray]],
    scene_id: str,
    position: Sequence[float],
    heading: float,
) -> Features:
    """Features of the panorama at a pose: render_fn(position, heading) + encoder, through the cache."""
    if cache.encoder_version != encoder.version:
        raise ValueError(f"FeatureCache is for encoder {cache.encoder_version}, encoder is {encoder.version}")
    return cache.get_or_compute(scene_id, position, heading, lambda p, h: encoder.encode(render_fn(p, h)))
