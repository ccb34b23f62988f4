"""Golden files: a case's outputs with the behaviour versions and the machine they were made on, and the comparison.

On the machine a golden was made on (same CPU model, vector ISA flags and torch version) a behaviour-neutral change
reproduces it exactly: every value is compared with ==. On another machine the discrete values (ints, bools,
strings, and the digest of the trained tensors is skipped) must match and floats within FLOAT_TOLERANCE
(relative and absolute), since float kernels differ by ISA. What the goldens cannot see: code paths no case runs
(the full-size networks, lattice and exact observations of real houses, predictor spaces, the depth encoder, house
generation, RxR-style episodes, CUDA), and differences below the tolerance on another machine.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from vlnrepro.io_utils import atomic_write_json
from vlnrepro.training import keys
from vlnrepro.training.provenance import machine_info

DATA = Path(__file__).resolve().parent / "data"
FLOAT_TOLERANCE = 1e-4
REGENERATE = "python tests/golden/regenerate.py"


def behaviour() -> dict[str, int]:
    """The behaviour versions the cases exercise."""
    return {"trainer": keys.TRAINER_BEHAVIOUR, "evaluation": keys.EVALUATION_BEHAVIOUR}


def machine() -> dict[str, Any]:
    """What decides whether floats can be compared exactly: CPU model, ISA flags, torch version."""
    info = machine_info()
    return {"cpu": info["cpu"], "isa": info["isa"], "torch": info["torch"]}


def path_of(case: str) -> Path:
    """The golden file of a case."""
    return DATA / f"{case}.json"


def write(case: str, outputs: Any) -> Path:
    """Write a case's golden file (atomically)."""
    return atomic_write_json(path_of(case), {"case": case, "behaviour": behaviour(), "machine": machine(),
                                             "outputs": json.loads(json.dumps(outputs))}, indent=1)


def differences(expected: Any, actual: Any, exact: bool, where: str = "") -> list[str]:
    """Where two JSON values differ (floats within FLOAT_TOLERANCE unless exact; `digest` keys only when exact)."""
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = [f"{where}: keys {sorted(set(expected) ^ set(actual))} on one side only"] if set(expected) != set(actual) else []
        for k in sorted(set(expected) & set(actual)):
            if k == "digest" and not exact:
                continue
            out += differences(expected[k], actual[k], exact, f"{where}.{k}")
        return out
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return [f"{where}: {len(expected)} items expected, {len(actual)} now"]
        return [d for i, (e, a) in enumerate(zip(expected, actual)) for d in differences(e, a, exact, f"{where}[{i}]")]
    if isinstance(expected, float) and isinstance(actual, (int, float)) and not isinstance(actual, bool) and not exact:
        both_nan = math.isnan(expected) and math.isnan(float(actual))
        if both_nan or math.isclose(expected, float(actual), rel_tol=FLOAT_TOLERANCE, abs_tol=FLOAT_TOLERANCE):
            return []
        return [f"{where}: {expected!r} expected, {actual!r} now"]
    if isinstance(expected, float) and isinstance(actual, float) and math.isnan(expected) and math.isnan(actual):
        return []
    return [] if expected == actual and type(expected) is type(actual) else [f"{where}: {expected!r} expected, {actual!r} now"]


def check(case: str, outputs: Any) -> None:
    """AssertionError unless the case's outputs reproduce its golden file under the current behaviour versions."""
    path = path_of(case)
    if not path.exists():
        raise AssertionError(f"{path}: no golden file for case {case!r}; make it with `{REGENERATE} {case}`")
    golden = json.loads(path.read_text())
    if golden["behaviour"] != behaviour():
        raise AssertionError(f"{path}: made under behaviour {golden['behaviour']}, the code is now {behaviour()}: the version "
                             f"was bumped, so regenerate the goldens (`{REGENERATE}`) and commit them with the bump")
    exact = golden["machine"] == machine()
    found = differences(golden["outputs"], json.loads(json.dumps(outputs)), exact)
    if found:
        shown = "\n  ".join(found[:12]) + (f"\n  ... {len(found) - 12} more" if len(found) > 12 else "")
        raise AssertionError(
            f"case {case!r} no longer reproduces {path} ({'exactly, same machine' if exact else f'within {FLOAT_TOLERANCE}, other machine'}) "
            f"while the behaviour versions are still {behaviour()}:\n  {shown}\nIf the change is meant to alter numbers, bump "
            "vlnrepro.training.keys.TRAINER_BEHAVIOUR / EVALUATION_BEHAVIOUR and regenerate the goldens; otherwise it is a bug.")
