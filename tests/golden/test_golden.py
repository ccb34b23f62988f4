"""Golden behaviour tests: each case of tests/golden/cases.py reproduces its recorded outputs (tests/golden/golden.py says
how they are compared and what they cannot see)."""

from __future__ import annotations

import json

import pytest

import cases
import golden


@pytest.mark.parametrize("case", sorted(cases.CASES))
def test_golden_outputs_reproduce(case: str) -> None:
    golden.check(case, cases.CASES[case]())


def test_golden_comparison_sees_changes_and_version_bumps(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(golden, "DATA", tmp_path)
    outputs = {"loss": 0.5, "decisions": 3, "trajectory": [[1.0, 0.0, 2.0, 0.25, 0.0]], "tensors": {"digest": "ab"}}
    golden.write("c", outputs)
    golden.check("c", outputs)  # the same outputs pass
    changed = json.loads(json.dumps(outputs)) | {"decisions": 4}
    with pytest.raises(AssertionError, match="decisions: 3 expected, 4 now"):
        golden.check("c", changed)
    with pytest.raises(AssertionError, match=r"loss: 0.5 expected, 0.5000001 now"):  # exact on the same machine
        golden.check("c", outputs | {"loss": 0.5000001})
    doc = json.loads((tmp_path / "c.json").read_text())
    (tmp_path / "c.json").write_text(json.dumps(doc | {"machine": {"cpu": "another"}}))
    golden.check("c", outputs | {"loss": 0.5000001, "tensors": {"digest": "cd"}})  # another CPU: tolerance, no digest
    with pytest.raises(AssertionError, match="decisions"):
        golden.check("c", changed)  # discrete values must still match
    (tmp_path / "c.json").write_text(json.dumps(doc | {"behaviour": {"trainer": 0, "evaluation": 0}}))
    with pytest.raises(AssertionError, match="regenerate the goldens"):
        golden.check("c", outputs)
