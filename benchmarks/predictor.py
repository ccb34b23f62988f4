"""Waypoint-predictor benchmarks: panorama feature extraction (frozen encoders) and, later, the predictor forward.

Run: .venv/bin/python benchmarks/predictor.py [--quick] [--threads 2]
Each section returns table rows and BENCH values; `main` prints one table per section and ends with
`BENCH <name>=<value> <unit>` lines. To add a section, write `def section_x(quick) -> Section` and append
it to SECTIONS (see the marked place below).
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from vlnrepro.encoders import DepthEncoderConfig, PanoramaEncoder, RGBEncoder, RGBEncoderConfig, make_depth_encoder


@dataclass
class Section:
    """A benchmark section: a titled table and its BENCH values {name: (value, unit)}."""

    title: str
    columns: list[str]
    rows: list[list[object]] = field(default_factory=list)
    bench: dict[str, tuple[float, str]] = field(default_factory=dict)


def time_ms(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of fn() in milliseconds after warm-up calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1000.0)
    return statistics.median(times)


def synthetic_panorama(rgb_res: int, depth_res: int, seed: int = 0) -> dict[str, np.ndarray]:
    """A random 12-view panorama (timing does not depend on content)."""
    rng = np.random.default_rng(seed)
    return {
        "rgb": rng.integers(0, 256, size=(12, rgb_res, rgb_res, 3), dtype=np.uint8),
        "depth": rng.uniform(0.2, 10.0, size=(12, depth_res, depth_res)).astype(np.float32),
    }


# ---------------------------------------------------------------------------------------------- features
def section_features(quick: bool) -> Section:
    """ms per 12-view panorama: RGB encoder, depth encoder and both (PanoramaEncoder.encode), at 64 px and paper res."""
    sec = Section("Panorama feature extraction (ms per 12-view panorama, median; rendering excluded)",
                  ["setting", "rgb res", "rgb net input", "depth res", "rgb ms", "depth ms", "total ms"])
    depth = make_depth_encoder(DepthEncoderConfig(), seed=0)  # same cost as the pretrained weights
    settings = [
        ("64 px (default: RGB upsampled to 128)", 64, 64, RGBEncoderConfig()),
        ("64 px, RGB native (no upsampling)", 64, 64, RGBEncoderConfig(min_input_size=0)),
        ("paper res", 224, 256, RGBEncoderConfig()),
    ]
    if quick:
        settings = [settings[0], settings[2]]
    reps = 3 if quick else 10
    for name, rgb_res, depth_res, rgb_cfg in settings:
        enc = PanoramaEncoder(RGBEncoder(rgb_cfg), depth)
        pano = synthetic_panorama(rgb_res, depth_res)
        n = reps if rgb_res <= 64 else max(2, reps // 2)
        with torch.no_grad():
            rgb_ms = time_ms(lambda: enc.rgb(pano["rgb"]), n)
            depth_ms = time_ms(lambda: enc.depth(pano["depth"]), n)
        total_ms = time_ms(lambda: enc.encode(pano), n)
        net_in = max(rgb_res, rgb_cfg.min_input_size)
        sec.rows.append([name, rgb_res, net_in, depth_res, round(rgb_ms, 1), round(depth_ms, 1), round(total_ms, 1)])
        if name.startswith("64 px (default"):
            sec.bench.update(features64_ms=(total_ms, "ms"), features64_rgb_ms=(rgb_ms, "ms"), features64_depth_ms=(depth_ms, "ms"))
        elif name == "paper res":
            sec.bench.update(features_paper_ms=(total_ms, "ms"), features_paper_rgb_ms=(rgb_ms, "ms"), features_paper_depth_ms=(depth_ms, "ms"))
    return sec


# ---------------------------------------------------------------------------------------------- predictor forward
def predictor_forward_ms(kind: str, size: str, reps: int, batch: int = 1) -> tuple[float, float, int]:
    """(heatmap forward ms, forward + NMS decode ms, parameters) per call on cached (random) features of one batch."""
    from vlnrepro.encoders import RGB_FEATURE_DIM
    from vlnrepro.predictor import WaypointPredictor, build_model, model_config_for_profile
    from vlnrepro.predictor.models import count_parameters

    cfg = model_config_for_profile(size, RGB_FEATURE_DIM, DepthEncoderConfig().feature_dim)
    torch.manual_seed(0)
    pred = WaypointPredictor(build_model(kind, cfg))
    rng = np.random.default_rng(0)
    feats = {"rgb": rng.normal(size=(batch, 12, cfg.rgb_dim)).astype(np.float32),
             "depth": rng.normal(size=(batch, 12, cfg.depth_dim)).astype(np.float32)}
    one = {k: v[0] for k, v in feats.items()}
    fwd = time_ms(lambda: pred.heatmaps(feats), reps, warmup=3)
    full = time_ms(lambda: pred.predict_waypoints(one), reps, warmup=3) if batch == 1 else float("nan")
    return fwd, full, count_parameters(pred.model)


def section_predictor_forward(quick: bool) -> Section:
    """ms per panorama of the predictor networks on cached features, ONE torch thread (the agents' per-step cost)."""
    sec = Section("Predictor forward on cached features (ms per panorama, median, 1 torch thread)",
                  ["model", "sizes", "params", "batch", "forward ms", "forward+NMS ms", "ms / panorama"])
    settings = [("transformer", "full", 1), ("transformer", "paper", 1), ("baseline", "full", 1), ("unet", "full", 1),
                ("transformer", "full", 32)]
    if quick:
        settings = [settings[0], settings[1], settings[4]]
    reps = 20 if quick else 100
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for kind, size, batch in settings:
            fwd, full, n_params = predictor_forward_ms(kind, size, reps, batch)
            sec.rows.append([kind, size, f"{n_params / 1e6:.2f} M", batch, round(fwd, 2),
                             "" if batch > 1 else round(full, 2), round(fwd / batch, 3)])
            if batch == 1 and kind == "transformer":
                sec.bench[f"predictor_forward_{size}_ms"] = (fwd, "ms")
                sec.bench[f"predictor_forward_nms_{size}_ms"] = (full, "ms")
            elif batch > 1:
                sec.bench[f"predictor_forward_batch{batch}_per_pano_ms"] = (fwd / batch, "ms")
    finally:
        torch.set_num_threads(old)
    sec.bench["predictor_forward_ms"] = sec.bench["predictor_forward_full_ms"]  # headline: project (full) sizes, last line
    return sec


SECTIONS: list[Callable[[bool], Section]] = [section_features, section_predictor_forward]


def print_section(sec: Section) -> None:
    """Print a section as an aligned text table."""
    cells = [sec.columns] + [[str(c) for c in r] for r in sec.rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(sec.columns))]
    print(f"\n{sec.title}")
    for k, row in enumerate(cells):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))


def main(argv: list[str] | None = None) -> None:
    """Run every section, print the tables, then the BENCH lines."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer settings and repeats (< 45 s)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    sections = [fn(args.quick) for fn in SECTIONS]
    for sec in sections:
        print_section(sec)
    print(f"\n(torch threads {args.threads}; {time.perf_counter() - t0:.1f} s)")
    for sec in sections:
        for name, (value, unit) in sec.bench.items():
            print(f"BENCH {name}={value:.2f} {unit}")


if __name__ == "__main__":
    main()
