"""Faster ways to run the frozen RGB encoder, each against today's path in the same run (not used by the library yet).

The feature lattices and notebook 03's predictor data are bound by the RGB encoder (EfficientNet-Lite0, 64 px views
upsampled to 128): cProfile puts ~45% of its time in conv2d and ~40% in BatchNorm, ReLU6 and padding. Variants:
- `inference_mode`: torch.inference_mode instead of no_grad (same kernels; bit-identical);
- `channels_last`: NHWC memory format (bit-identical here, speed depends on the oneDNN kernels);
- `fold_bn`: every eval-mode BatchNorm folded into the preceding convolution (scale into the weights, shift into a
  bias), BatchNorm replaced by identity — not bit-identical; the max |difference| of the pooled features is printed.

Run: .venv/bin/python benchmarks/encoder_variants.py [--quick] [--threads 1]
Prints one table, then `BENCH <name>=<value> <unit>` lines (ratios > 1 = faster than today's path).
"""

from __future__ import annotations

import argparse
import copy
from typing import Callable

import numpy as np
import torch
from torch import nn

from predictor import time_ms  # the sibling benchmark script's timer (benchmarks/ is on sys.path when run)
from vlnrepro.encoders import RGBEncoder

FOLDS = (("_conv_stem", "_bn0"), ("_conv_head", "_bn1"))
BLOCK_FOLDS = (("_expand_conv", "_bn0"), ("_depthwise_conv", "_bn1"), ("_project_conv", "_bn2"))


def fold_batchnorm(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> None:
    """Fold an eval-mode BatchNorm into the convolution before it (in place)."""
    scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
    conv.weight.data.mul_(scale.view(-1, 1, 1, 1))
    shift = bn.bias.detach() - bn.running_mean * scale
    bias = shift if conv.bias is None else conv.bias.detach() * scale + shift
    conv.bias = nn.Parameter(bias.clone(), requires_grad=False)


def folded_copy(net: nn.Module) -> nn.Module:
    """A copy of the EfficientNet-Lite with every BatchNorm folded into its convolution."""
    net = copy.deepcopy(net).eval()
    pairs = [(net, c, b) for c, b in FOLDS] + [(blk, c, b) for blk in net._blocks for c, b in BLOCK_FOLDS if hasattr(blk, c)]
    for owner, conv_name, bn_name in pairs:
        fold_batchnorm(getattr(owner, conv_name), getattr(owner, bn_name))
        setattr(owner, bn_name, nn.Identity())
    return net


def main(argv: list[str] | None = None) -> None:
    """Time today's RGB path and the variants on one 12-view 64-px panorama (batched as the lattice builder does)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (< 30 s)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--panoramas", type=int, default=4, help="panoramas per encoder call (the lattice builder: 8)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    repeats = 3 if args.quick else 9
    enc = RGBEncoder()
    images = np.random.default_rng(0).integers(0, 256, size=(12 * args.panoramas, 64, 64, 3), dtype=np.uint8)
    x = enc.preprocess(images)
    net, folded = enc.net, folded_copy(enc.net)
    nhwc = copy.deepcopy(net).to(memory_format=torch.channels_last)
    x_nhwc = x.contiguous(memory_format=torch.channels_last)

    def pooled(model: nn.Module, inp: torch.Tensor) -> torch.Tensor:
        return model.extract_features(inp).mean(dim=(2, 3))

    with torch.no_grad():
        ref = pooled(net, x)
        variants: dict[str, tuple[Callable[[], object], torch.Tensor]] = {
            "today (no_grad)": (lambda: pooled(net, x), ref),
            "channels_last": (lambda: pooled(nhwc, x_nhwc), pooled(nhwc, x_nhwc)),
            "fold_bn": (lambda: pooled(folded, x), pooled(folded, x)),
        }
        timings = {name: time_ms(fn, repeats) for name, (fn, _) in variants.items()}
    with torch.inference_mode():
        timings["inference_mode"] = time_ms(lambda: pooled(net, x), repeats)
        inf_out = pooled(net, x).clone()
    outputs = {name: out for name, (_, out) in variants.items()} | {"inference_mode": inf_out}
    base = timings["today (no_grad)"]
    print(f"RGB encoder, {args.panoramas} x 12 views of 64 px upsampled to {enc.config.min_input_size}, "
          f"{args.threads} thread(s), median of {repeats}")
    print(f"{'variant':18s} {'ms / panorama':>14s} {'speed-up':>9s} {'max |diff|':>11s}")
    for name, ms in timings.items():
        diff = float((outputs[name] - ref).abs().max())
        print(f"{name:18s} {ms / args.panoramas:14.1f} {base / ms:9.2f} {diff:11.2e}")
    print(f"BENCH rgb_panorama_ms={base / args.panoramas:.2f} ms")
    for name in ("inference_mode", "channels_last", "fold_bn"):
        print(f"BENCH rgb_{name}_ratio={base / timings[name]:.3f} x")
    print(f"BENCH rgb_fold_bn_maxdiff={float((outputs['fold_bn'] - ref).abs().max()):.2e} abs")


if __name__ == "__main__":
    main()
