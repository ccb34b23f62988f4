"""Regenerate the golden files (all cases, or those named): `python tests/golden/regenerate.py [CASE ...]`.

Run it after bumping a behaviour version (vlnrepro.training.keys), on one thread as the tests do, and commit the files."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parents[1])]

import torch  # noqa: E402

import cases  # noqa: E402
import golden  # noqa: E402


def main(names: list[str]) -> int:
    """Write the golden file of each case; 2 for an unknown case."""
    unknown = sorted(set(names) - set(cases.CASES))
    if unknown:
        print(f"unknown case(s) {unknown}; known: {sorted(cases.CASES)}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    for name in names or list(cases.CASES):
        print(golden.write(name, cases.CASES[name]()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
