"""vlnrepro.cpu_kernels: the kernel modes' environments, the Makefile's use of them, and a child started with the cap."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from vlnrepro import cpu_kernels
from vlnrepro.cpu_kernels import COMMON, VARIABLES, kernel_environment

ROOT = Path(__file__).resolve().parents[1]


def test_modes_and_the_frozen_common_environment():
    assert kernel_environment("native") == {}
    assert kernel_environment("avx2") == {"ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "MKL_CBWR": "AVX2",
                                          "ONEDNN_MAX_CPU_ISA": "AVX2"}
    assert set(VARIABLES) == set(COMMON)
    with pytest.raises(TypeError):
        COMMON["MKL_CBWR"] = "AUTO"  # type: ignore[index]
    env = kernel_environment("avx2")
    env["MKL_CBWR"] = "changed"
    assert COMMON["MKL_CBWR"] == "AVX2"  # a copy, not the mapping
    with pytest.raises(ValueError, match="native, avx2"):
        kernel_environment("avx512")


def test_the_makefile_runs_test_reproduce_and_smoke_through_the_mode():
    text = (ROOT / "Makefile").read_text()
    assert re.search(r"^CPU_KERNELS \?= native$", text, re.M)
    assert re.search(r"^KERNELS = \$\(PY\) -m vlnrepro\.cpu_kernels \$\(CPU_KERNELS\)$", text, re.M)
    for target in ("reproduce", "smoke", "test"):
        recipe = re.search(rf"^{target}: .*\n((?:\t.*\n)+)", text, re.M)
        assert recipe and recipe.group(1).startswith("\t$(KERNELS) $(PY) -m "), target


def test_cli_prints_the_variables_and_rejects_unknown_modes(capsys):
    assert cpu_kernels.main(["avx2"]) == 0
    assert capsys.readouterr().out.splitlines() == [f"{k}={v}" for k, v in COMMON.items()]
    assert cpu_kernels.main(["fast"]) == 2 and "native, avx2" in capsys.readouterr().err


CHILD = """
import json, os, torch
torch.set_num_threads(1)
torch.mm(torch.randn(64, 64), torch.randn(64, 64))  # MKL sgemm: MKL_VERBOSE names its CNR mode
torch.nn.functional.conv2d(torch.randn(2, 3, 32, 32), torch.randn(8, 3, 3, 3))  # oneDNN: ONEDNN_VERBOSE names its ISA
print("RESULT " + json.dumps({"capability": torch.backends.cpu.get_cpu_capability(),
                              "env": {k: os.environ.get(k) for k in %r}}))
""" % (VARIABLES,)


def test_a_child_started_with_the_cap_reports_the_capped_kernel_paths():
    """ATen's capability is AVX2 at most (AVX512 on an AVX-512 CPU without the cap), MKL runs in CNR mode (AVX2 on
    Intel, AUTO elsewhere) and oneDNN reports an ISA below AVX-512."""
    env = {k: v for k, v in os.environ.items() if k not in VARIABLES} | {"MKL_VERBOSE": "1", "ONEDNN_VERBOSE": "1"}
    p = subprocess.run([sys.executable, "-m", "vlnrepro.cpu_kernels", "avx2", sys.executable, "-c", CHILD], env=env,
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    out = p.stdout + p.stderr
    result = json.loads(next(ln for ln in out.splitlines() if ln.startswith("RESULT "))[7:])
    assert result["env"] == dict(COMMON)
    assert result["capability"] in ("AVX2", "DEFAULT")
    cnr = set(re.findall(r"SGEMM\(.*?CNR:(\S+)", out))
    assert cnr and "OFF" not in cnr and cnr <= {"AVX2", "AUTO"}, cnr
    isa = re.search(r"onednn_verbose,.*info,cpu,isa:(.*)", out)
    assert isa and "AVX-512" not in isa.group(1) and "AMX" not in isa.group(1), isa and isa.group(1)
