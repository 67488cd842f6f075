"""The documentation's tutorials run: their code cells (jupytext text files, split into
cells as a notebook would be) are executed in order, in this process, at the small sizes
of ``GRAINPIPE_TUTORIAL_QUICK=1``, each cell's last expression shown as a notebook would
show it (``repr``, and ``_repr_html_`` where it has one). The site build (``mkdocs build
--strict``, in CI) executes them as Jupyter notebooks at full size.

In-process rather than in a Jupyter kernel: a kernel costs each tutorial about 4 s of
start-up and imports (seven tutorials: a tenth of the suite's budget).
"""

import ast
import contextlib
import io
import os
from pathlib import Path

import pytest

TUTORIALS = sorted((Path(__file__).resolve().parents[1] / "docs" / "tutorials").glob("*.py"))


def _run_cell(source: str, namespace: dict, name: str) -> None:
    tree = ast.parse(source, filename=name)
    last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
    exec(compile(tree, name, "exec"), namespace)
    if last is not None:
        value = eval(compile(ast.Expression(last.value), name, "eval"), namespace)
        if value is not None:
            repr(value)
            if hasattr(value, "_repr_html_"):
                value._repr_html_()


@pytest.mark.timeout(300)
@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs(path, tmp_path, monkeypatch):
    jupytext = pytest.importorskip("jupytext")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setenv("GRAINPIPE_TUTORIAL_QUICK", "1")
    monkeypatch.chdir(tmp_path)
    cells = [c.source for c in jupytext.read(path).cells if c.cell_type == "code"]
    assert cells
    namespace = {"__name__": "__main__"}
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            for i, source in enumerate(cells):
                _run_cell(source, namespace, f"{path.name}, cell {i + 1}")
    finally:
        plt.close("all")
    assert out.getvalue().strip(), "the tutorial printed nothing"


def test_there_are_the_seven_tutorials():
    assert [p.stem for p in TUTORIALS] == ["01_first_simulation", "02_density_waves",
                                           "03_sweep", "04_recordings", "05_closed_pipe",
                                           "06_free_fall", "07_atlas"]
    assert os.path.exists(TUTORIALS[0])
