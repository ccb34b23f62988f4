"""Which CPU kernel path the numerical libraries take: the one place that sets it (issue 50; off by default).

torch picks its float kernels per CPU when a process starts, from three libraries that each read their own
environment variable once: ATen's own vectorised kernels (elementwise, reductions, softmax, norms: ATEN_CPU_CAPABILITY),
MKL's BLAS (every fp32 Linear/matmul on CPU: MKL_ENABLE_INSTRUCTIONS caps the ISA, MKL_CBWR switches on its
conditional numerical reproducibility mode) and oneDNN (convolutions, bf16 matmuls: ONEDNN_MAX_CPU_ISA). Modes:

- "native": nothing is set; every library takes the fastest path of the CPU it runs on (the default).
- "avx2": COMMON below, the AVX2 path on every x86-64 CPU that has AVX2 (no AVX-512 kernels), MKL in CNR mode.

Caveat measured for issue 50 (benchmarks/cpu_kernels.py): MKL honours MKL_CBWR=AVX2 on Intel CPUs only; on AMD CPUs it
falls back to the AUTO branch (MKL_VERBOSE reports `CNR:AUTO`), which keeps MKL's ISA dispatch (capped here by
MKL_ENABLE_INSTRUCTIONS) but fixes cache sizes, reductions and scheduling. Identical bits across CPUs in mode "avx2" are
therefore plausible between AMD CPUs with AVX2, not promised between AMD and Intel; only a run of the same case on
both CPUs can show it.

Usage: ``python -m vlnrepro.cpu_kernels MODE COMMAND [ARGS...]`` runs COMMAND with the mode's variables set (the
Makefile's CPU_KERNELS); ``python -m vlnrepro.cpu_kernels MODE`` prints them as NAME=VALUE lines. The variables only take
effect in a process started with them: setting them in a running Python after torch is imported changes nothing.
"""

from __future__ import annotations

import os
import sys
from types import MappingProxyType
from typing import Mapping

COMMON: Mapping[str, str] = MappingProxyType({
    "ATEN_CPU_CAPABILITY": "avx2",  # ATen: no AVX-512 kernels (a no-op on a CPU without AVX-512)
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",  # MKL: dispatch to AVX2 kernels at most
    "MKL_CBWR": "AVX2",  # MKL conditional numerical reproducibility (AVX2 branch; AUTO on non-Intel CPUs)
    "ONEDNN_MAX_CPU_ISA": "AVX2",  # oneDNN: no AVX-512 / AMX kernels
})
MODES: Mapping[str, Mapping[str, str]] = MappingProxyType({"native": MappingProxyType({}), "avx2": COMMON})
VARIABLES = tuple(COMMON)  # every variable a mode may set


def kernel_environment(mode: str) -> dict[str, str]:
    """The environment variables of a kernel mode ("native": none, "avx2": COMMON), to add to a child's environment."""
    if mode not in MODES:
        raise ValueError(f"unknown CPU kernel mode {mode!r}; choose one of: {', '.join(MODES)}")
    return dict(MODES[mode])


def main(argv: list[str] | None = None) -> int:
    """`MODE [COMMAND ...]`: exec COMMAND with the mode's variables added, or print them without a command."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        print(f"usage: python -m vlnrepro.cpu_kernels {{{','.join(MODES)}}} [COMMAND ARGS...]", file=sys.stderr)
        return 2
    try:
        env = kernel_environment(args[0])
    except ValueError as e:
        print(f"vlnrepro.cpu_kernels: {e}", file=sys.stderr)
        return 2
    if len(args) == 1:
        for name, value in env.items():
            print(f"{name}={value}")
        return 0
    try:
        os.execvpe(args[1], args[1:], {**os.environ, **env})  # replaces this process
    except OSError as e:
        print(f"vlnrepro.cpu_kernels: cannot run {args[1]!r}: {e}", file=sys.stderr)
    return 127


if __name__ == "__main__":
    raise SystemExit(main())
