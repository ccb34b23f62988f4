"""Non-maximum suppression on a 120 x 12 waypoint heatmap -> at most K (angle_bin, dist_bin, score) peaks.

``variant="clean"`` (default): greedy on the raw scores. Each peak at (k, j) suppresses the angle bins
k - angle_window .. k + angle_window INCLUSIVE (default +-5 bins = +-15 deg, 11 bins), wrapping at
360 deg, along ALL distances (``dist_window=None``) or along j +- dist_window inclusive. A peak is kept
only if its score >= ``threshold`` (default 3.0 = 30% of the target peak; calibrate on val with
``vlnrepro.predictor.evaluate.select_threshold``). Peaks are returned in decreasing score order; ties go to the
lowest (k, j).

``variant="released"``: our reading of the released code's NMS (docs/design.md §6): softmax over all 1440 cells
first; the map is padded with ONE wrapped angle row on each side (122 rows; no full wrap); each of
at most K peaks zeroes rows y-7 .. y+6 and columns x-5 .. x+4 of the padded map (asymmetric,
clipped at the edges); peaks found in the padding rows are dropped. ``threshold`` then applies to
the softmax probabilities (default 0: keep every peak, as the released code). Scores returned are the probabilities.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vlnrepro.predictor.geometry import N_ANGLES, N_DISTS


class Peak(NamedTuple):
    """One NMS peak."""

    angle_bin: int
    dist_bin: int
    score: float


@dataclass(frozen=True)
class NMSConfig:
    """NMS settings (see module docstring)."""

    variant: str = "clean"  # "clean" | "released"
    max_peaks: int = 5
    angle_window: int = 5  # +- bins, inclusive (clean); released uses its own 7 / 5 window
    dist_window: int | None = None  # None = suppress along all distances (clean)
    threshold: float | None = None  # minimal score of a kept peak; None = variant default (DEFAULT_THRESHOLD)

    def __post_init__(self) -> None:
        """Validate the variant and sizes."""
        if self.variant not in ("clean", "released"):
            raise ValueError(f"NMSConfig.variant: expected 'clean' or 'released', got {self.variant!r}")
        if self.max_peaks < 0 or self.angle_window < 0 or (self.dist_window is not None and self.dist_window < 0):
            raise ValueError("NMSConfig: max_peaks and windows must be >= 0")

    @property
    def min_score(self) -> float:
        """The threshold in effect (raw heatmap scale for clean, probability for released)."""
        return DEFAULT_THRESHOLD[self.variant] if self.threshold is None else self.threshold


DEFAULT_THRESHOLD = {"clean": 3.0, "released": 0.0}  # clean: 30% of the target peak 10
RELEASED_WINDOW = (7, 5)  # (angle rows, distance columns) half-sizes of the released code


def _check(heatmap: np.ndarray) -> np.ndarray:
    """Validate a (120, 12) heatmap and return it as float64."""
    h = np.asarray(heatmap, dtype=np.float64)
    if h.shape != (N_ANGLES, N_DISTS):
        raise ValueError(f"nms: heatmap must have shape ({N_ANGLES}, {N_DISTS}), got {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("nms: heatmap contains non-finite values")
    return h


def nms_clean(heatmap: np.ndarray, cfg: NMSConfig = NMSConfig()) -> list[Peak]:
    """Greedy NMS with a circular +-angle_window (inclusive) window along all (or +-dist_window) distances."""
    h = _check(heatmap)
    s = h.copy()
    peaks: list[Peak] = []
    offsets = np.arange(-cfg.angle_window, cfg.angle_window + 1)
    for _ in range(cfg.max_peaks):
        idx = int(np.argmax(s))
        k, j = divmod(idx, N_DISTS)
        if s[k, j] == -np.inf or s[k, j] < cfg.min_score:
            break
        peaks.append(Peak(k, j, float(h[k, j])))
        rows = np.mod(k + offsets, N_ANGLES)
        if cfg.dist_window is None:
            s[rows, :] = -np.inf
        else:
            s[rows, max(0, j - cfg.dist_window) : j + cfg.dist_window + 1] = -np.inf
    return peaks


def softmax_map(heatmap: np.ndarray) -> np.ndarray:
    """Softmax over all cells of a heatmap (numerically stable)."""
    h = np.asarray(heatmap, dtype=np.float64)
    e = np.exp(h - h.max())
    return e / e.sum()


def nms_released(heatmap: np.ndarray, cfg: NMSConfig = NMSConfig(variant="released")) -> list[Peak]:
    """The released code's NMS: softmax, 1-row wrap padding, asymmetric 7/5 window, padding peaks dropped."""
    p = softmax_map(_check(heatmap))
    wrapped = np.concatenate([p[-1:], p, p[:1]], axis=0)
    supp = wrapped.copy()
    out = np.zeros_like(wrapped)
    wy, wx = RELEASED_WINDOW
    for _ in range(cfg.max_peaks):
        idx = int(np.argmax(supp))
        y, x = divmod(idx, N_DISTS)
        if supp[y, x] <= 0.0:
            break
        out[y, x] = wrapped[y, x]
        supp[max(0, y - wy) : y + wy, max(0, x - wx) : x + wx] = 0.0
    out = out[1:-1]
    ks, js = np.nonzero(out)
    peaks = [Peak(int(k), int(j), float(out[k, j])) for k, j in zip(ks, js) if out[k, j] >= cfg.min_score]
    return sorted(peaks, key=lambda q: (-q.score, q.angle_bin, q.dist_bin))


def nms(heatmap: np.ndarray, cfg: NMSConfig = NMSConfig()) -> list[Peak]:
    """Dispatch on cfg.variant."""
    return nms_clean(heatmap, cfg) if cfg.variant == "clean" else nms_released(heatmap, cfg)


def nms_batch(heatmaps: np.ndarray, cfg: NMSConfig = NMSConfig()) -> list[list[Peak]]:
    """NMS for each of (B, 120, 12) heatmaps."""
    return [nms(h, cfg) for h in np.asarray(heatmaps)]
