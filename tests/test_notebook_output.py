"""An executed copy holds no progress bars: the kernels `reproduce` starts draw tqdm on its terminal (regenerate)."""

import json

import pytest

from vlnrepro.experiments import regenerate

from test_regenerate import _notebook  # the parameters cell reproduce fills in, then one code cell

BODY = """import sys, time, warnings
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from tqdm.auto import tqdm
from tqdm import tqdm as text_tqdm, trange
for _ in tqdm(range(300), desc="building cache"):
    pass
for _ in text_tqdm(range(300), desc="text bar"):
    pass
for _ in trange(3, desc="trange bar"):
    pass
with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:  # a worker: its stderr is the notebook's
    pool.submit(exec, "from tqdm.auto import tqdm\\nfor _ in tqdm(range(5), desc='worker bar'):\\n    pass").result()
warnings.warn("a warning that stays")
print("a note on stderr", file=sys.stderr)
print("first", flush=True)
time.sleep(0.3)  # sent as two stream messages
print("done")"""


@pytest.mark.slow
def test_progress_bars_go_to_the_terminal_not_into_the_executed_copy(tmp_path, capfd):
    source = tmp_path / "tqdm_loop.ipynb"
    _notebook(source, BODY)  # a cell with tqdm loops (widget and text bars, a spawned worker), a warning, a stderr line
    regenerate.run_notebook(source, tmp_path / "out", "smoke", "../shared/data", 0, 120)  # the path reproduce takes
    executed = json.loads((tmp_path / "out" / "notebooks" / source.name).read_text())
    outputs = [o for c in executed["cells"] for o in c.get("outputs", [])]
    text = "".join("".join(o.get("text", "")) for o in outputs)
    assert not any("application/vnd.jupyter.widget-view+json" in o.get("data", {}) for o in outputs)
    assert "widgets" not in executed["metadata"]
    assert "it/s" not in text and "%|" not in text and "\r" not in text and "worker bar" not in text
    assert "a warning that stays" in text and "a note on stderr" in text and "done" in text  # other stderr stays
    streams = [(o["name"], "".join(o["text"])) for o in outputs if o["output_type"] == "stream"]
    assert sorted(name for name, _ in streams) == ["stderr", "stdout"] and dict(streams)["stdout"] == "first\ndone\n"  # one each
    terminal = capfd.readouterr().err  # the kernel's own stderr is that of the process that started it
    assert "building cache: 100%" in terminal and "text bar: 100%" in terminal and "trange bar: 100%" in terminal
