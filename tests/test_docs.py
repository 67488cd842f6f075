"""The README's code blocks run as written (the docstring examples run as doctests:
``--doctest-modules`` over ``src/grainpipe``)."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.timeout(120)
def test_readme_python_blocks_run_in_order(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # they write files (a checkpoint)
    blocks = _blocks("python")
    assert len(blocks) >= 2
    namespace: dict = {}
    for code in blocks:  # later blocks use the simulation of the first, as a reader would
        exec(compile(code, str(README), "exec"), namespace)
    assert namespace["sim"].time > 0 and namespace["m"].flow_rate > 0


def test_readme_toml_block_is_a_valid_run_config(tmp_path):
    from grainpipe.config import load_config

    (block,) = _blocks("toml")
    cfg = tmp_path / "run.toml"
    cfg.write_text(block)
    assert load_config(cfg, "run")["mu"] == 0.30
