"""The documentation's tutorials run as notebooks (jupytext text files executed by
nbclient, at the small sizes of ``GRAINPIPE_TUTORIAL_QUICK=1``); the site build (``mkdocs
build --strict``, in CI) executes them at full size."""

import os
from pathlib import Path

import pytest

TUTORIALS = sorted((Path(__file__).resolve().parents[1] / "docs" / "tutorials").glob("*.py"))


@pytest.mark.timeout(300)
@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs_as_a_notebook(path, tmp_path, monkeypatch):
    jupytext = pytest.importorskip("jupytext")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("GRAINPIPE_TUTORIAL_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = jupytext.read(path)
    nbclient.NotebookClient(nb, timeout=240, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any(o.get("output_type") in ("stream", "execute_result", "display_data")
               for o in outputs)


def test_there_are_the_five_tutorials():
    assert [p.stem for p in TUTORIALS] == ["01_first_simulation", "02_density_waves",
                                           "03_sweep", "04_recordings", "05_closed_pipe"]
    assert os.path.exists(TUTORIALS[0])
