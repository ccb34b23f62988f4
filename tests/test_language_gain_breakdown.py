"""diagnostics/language_gain_breakdown.py: paired SR differences per quantile bin, and a clear error for missing stats."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest


def test_breakdown_bins_pair_the_episodes_and_find_a_gain_only_where_it_is(diagnostic) -> None:
    mod = diagnostic("language_gain_breakdown")
    n = 300
    length = np.linspace(5.0, 12.0, n)
    lang = (np.arange(n) % 2 == 0).astype(float)
    blind = lang.copy()
    blind[200:] = 0.0  # the blind twin fails the longest third: the language gain is there only
    table = pd.DataFrame({"geodesic_m": length, "lang": lang, "blind": blind})
    out = mod.breakdown(table, "geodesic_m")
    assert list(out["episodes"]) == [100, 100, 100]
    cells = list(out["SR language / blind: difference [95%]"])
    assert cells[0].startswith(" 50.0 /  50.0:  +0.0") and cells[1].startswith(" 50.0 /  50.0:  +0.0")
    assert cells[2].startswith(" 50.0 /   0.0: +50.0")
    lo = float(cells[2].split("[")[1].split(",")[0])
    assert 35.0 < lo < 50.0  # the interval excludes zero where the gain is


def test_missing_stats_name_the_file(tmp_path, diagnostic) -> None:
    mod = diagnostic("language_gain_breakdown")
    with pytest.raises(FileNotFoundError, match="stats_ep_ckpt_val_unseen.json: no per-episode stats"):
        mod.read_stats(tmp_path / "run" / "stats_ep_ckpt_val_unseen.json")
