"""The fallback of diagnostics/empty_candidates_probe.py: an empty NMS result becomes the heatmap's best cell."""

from __future__ import annotations

import numpy as np

from vlnrepro.agents import candidates
from vlnrepro.predictor.api import peak_to_candidate
from vlnrepro.predictor.nms import Peak


def test_fallback_only_when_nms_keeps_nothing(monkeypatch, diagnostic) -> None:
    probe = diagnostic("empty_candidates_probe")
    counts = {"lists": 0, "fallbacks": 0}
    patched = probe.with_fallback(counts)
    low = np.full((120, 12), -100.0, np.float32)
    low[37, 5] = -50.0  # below any NMS threshold, but the best cell
    wps, _ = patched(None, None, low)
    assert counts == {"lists": 1, "fallbacks": 1}
    assert len(wps) == 1 and (wps[0].angle_bin, wps[0].dist_bin) == (37, 5)
    assert wps[0] == peak_to_candidate(Peak(37, 5, -50.0))
    high = low.copy()
    high[80, 3] = 50.0  # a real peak: NMS keeps it, no fallback
    wps, _ = patched(None, None, high)
    assert counts == {"lists": 2, "fallbacks": 1}
    assert [(w.angle_bin, w.dist_bin) for w in wps] == [(80, 3)]
    assert candidates.predicted_waypoints is not patched  # the probe patches only when it runs
