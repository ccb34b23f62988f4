"""The papermill regeneration: runs notebooks, skips finished ones, reports the failing cell."""

import nbformat
import pytest

from vlnrepro.experiments import regenerate


def _notebook(path, body, extra_params=""):
    nb = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell('profile = "smoke"\ndata_root = "../shared/data"\noutput_dir = "x"\nseed = 0' + extra_params)
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell(body)]
    nb.metadata["kernelspec"] = {"name": "vlnrepro", "display_name": "vlnrepro", "language": "python"}
    nbformat.write(nb, str(path))


@pytest.mark.slow
def test_reproduce_keeps_going_reports_failure_and_skips_up_to_date(tmp_path, monkeypatch):
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    _notebook(nbdir / "01_ok.ipynb", "from pathlib import Path\nfrom vlnrepro.experiments import RunCache\n"
              "Path(output_dir, 'ran.txt').write_text(profile)\n"
              "RunCache(Path(output_dir, 'cache', 'runs')).get_or_run({'what': 'demo'}, lambda d: {'v': 1})")
    _notebook(nbdir / "02_bad.ipynb", "x = 1\nraise ValueError('broken on purpose')")
    _notebook(nbdir / "03_ok.ipynb", "print(seed)")
    monkeypatch.setattr(regenerate, "NOTEBOOK_DIR", nbdir)
    monkeypatch.setattr(regenerate, "library_hash", lambda: "fixed")  # others may edit sources meanwhile
    monkeypatch.setattr(regenerate, "discover", lambda only=(), notebook_dir=nbdir: sorted(nbdir.glob("*.ipynb")))
    res = regenerate.reproduce("smoke", output_root=tmp_path / "results")
    assert [r.status for r in res] == ["ok", "failed", "ok"]
    assert res[0].cache_counts() == {"reused": {}, "built": {"demo": 1}} and res[2].cache == ()
    assert "ValueError" in res[1].error and "cell 2 of the executed copy" in res[1].error  # papermill inserts the injected-parameters cell
    assert (tmp_path / "results" / "smoke" / "ran.txt").read_text() == "smoke"
    assert (tmp_path / "results" / "smoke" / "notebooks" / "02_bad.ipynb").exists()
    text = regenerate.report(res)
    assert "1 notebook(s) FAILED" in text and "02_bad" in text
    # rerun: finished notebooks are skipped, the failed one runs again
    res2 = regenerate.reproduce("smoke", output_root=tmp_path / "results")
    assert [r.status for r in res2] == ["skipped", "failed", "skipped"]
    # a library change reruns everything
    monkeypatch.setattr(regenerate, "library_hash", lambda: "changed")
    res3 = regenerate.reproduce("smoke", only=["01"], output_root=tmp_path / "results")
    assert [r.status for r in res3][0] == "ok"
    assert res3[0].cache_counts() == {"reused": {"demo": 1}, "built": {}}  # the rerun reports the cache entry it reused
    assert "cache reused: demo 1; built: none" in regenerate.report(res3)
    report_file = regenerate.read_json(tmp_path / "results" / "smoke" / regenerate.CACHE_REPORT_FILE)
    assert report_file["01_ok"]["entries"][0]["reused"] is True


def test_discover_only_filters_by_prefix():
    books = regenerate.discover(["00_metrics"])
    assert [b.stem for b in books] == ["00_metrics_walkthrough"]
    with pytest.raises(SystemExit, match="no notebook"):
        regenerate.discover(["zz_nothing"])


def test_summary_notebook_runs_last(tmp_path):
    for name in ["99_summary", "A1_x", "00_a", "03_b"]:
        _notebook(tmp_path / f"{name}.ipynb", "pass")
    assert [p.stem for p in regenerate.discover(notebook_dir=tmp_path)] == ["00_a", "03_b", "A1_x", "99_summary"]


def _executed(path, injected: str) -> None:
    """An executed copy as papermill leaves it: the parameters cell, then the injected-parameters cell."""
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell(injected)
    cell.metadata["tags"] = ["injected-parameters"]
    nb.cells = [nbformat.v4.new_code_cell("rows = []"), cell, nbformat.v4.new_code_cell("print(rows)")]
    nbformat.write(nb, str(path))


def test_recorded_params_are_the_injected_ones_beyond_what_reproduce_sets(tmp_path):
    path = tmp_path / "04_table4.ipynb"
    _executed(path, '# Parameters\nprofile = "full"\ndata_root = "../shared/data"\noutput_dir = "results/full"\nseed = 0\n'
                    'rows = ["1", "no-language:cma"]\ntime_seed = 1\n')
    assert regenerate.recorded_params(path) == {"rows": ["1", "no-language:cma"], "time_seed": 1}
    assert regenerate.recorded_params(tmp_path / "absent.ipynb") == {}
    _executed(path, 'profile = "full"\n')
    assert regenerate.recorded_params(path) == {}
    _executed(path, 'rows = list(range(3))\n')
    with pytest.raises(regenerate.DataError, match="04_table4.ipynb.*injected-parameters.rows"):
        regenerate.recorded_params(path)
    _executed(path, 'rows = ["1",\n')
    with pytest.raises(regenerate.DataError, match="04_table4.ipynb.*injected-parameters.*not Python"):
        regenerate.recorded_params(path)


@pytest.mark.slow
def test_a_rerun_takes_the_parameters_its_executed_copy_records(tmp_path, monkeypatch):
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    _notebook(nbdir / "04_rows.ipynb", "import json, pathlib\npathlib.Path(output_dir, 'rows.json').write_text(json.dumps(rows))",
              extra_params="\nrows = []")
    monkeypatch.setattr(regenerate, "library_hash", lambda: "fixed")
    monkeypatch.setattr(regenerate, "discover", lambda only=(), notebook_dir=nbdir: sorted(nbdir.glob("*.ipynb")))
    out = tmp_path / "results"
    rows = lambda: regenerate.read_json(out / "smoke" / "rows.json")  # noqa: E731
    regenerate.reproduce("smoke", output_root=out, params={"rows": ["4"]})
    assert rows() == ["4"]
    res = regenerate.reproduce("smoke", output_root=out, force=True)  # a fresh clone's `make reproduce`: the recorded rows
    assert rows() == ["4"] and res[0].params == (("rows", ["4"]),) and 'params: rows=["4"]' in regenerate.report(res)
    assert regenerate.read_json(out / "smoke" / regenerate.STATUS_FILE)["04_rows"]["params"] == {"rows": ["4"]}
    regenerate.reproduce("smoke", output_root=out, force=True, recorded=False)  # the notebook's own default
    assert rows() == []
