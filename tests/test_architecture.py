"""The kernel stays numba only: no I/O, no high-level imports. Its modules (the layout,
the physics seam, the queue, the event loop, the wave kernel) may import each other,
nothing above them."""

import ast
from pathlib import Path

import pytest

import grainpipe

ALLOWED = {"__future__", "math", "numpy", "numba", "llvmlite"}  # llvmlite: numba's LLVM layer
KERNEL = {"_layout", "_physics", "_queue", "_kernel", "_wave_kernel"}


@pytest.mark.parametrize("module", sorted(KERNEL))
def test_kernel_imports_only_numeric_modules_and_each_other(module):
    src = Path(grainpipe.__file__).with_name(f"{module}.py").read_text()
    imported, internal = set(), set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                assert node.level == 1 and node.module in KERNEL, \
                    f"{module} imports .{node.module}: only kernel modules may be imported"
                internal.add(node.module)
            else:
                imported.add(node.module.split(".")[0])
    assert imported <= ALLOWED, imported - ALLOWED
    assert module not in internal


def test_the_numba_cache_guard_flushes_when_a_kernel_module_changes(tmp_path):
    import types

    from grainpipe import _numba_cache as G

    flushed = []

    class Cache:
        _cache_path = str(tmp_path)

        def flush(self):
            flushed.append(1)

    def njitted():
        pass

    mod = types.ModuleType("fake_kernel")
    src = tmp_path / "fake_kernel.py"
    src.write_text("x = 1\n")
    mod.__file__ = str(src)
    njitted.__module__ = "fake_kernel"
    fn = types.SimpleNamespace(py_func=njitted, _cache=Cache())
    mod.f = fn
    assert G.refresh([mod]) and flushed == [1]  # no stamp yet
    assert not G.refresh([mod]) and flushed == [1]  # unchanged: the cache is kept
    src.write_text("x = 2\n")  # a kernel module changed
    assert G.refresh([mod]) and flushed == [1, 1]
    assert (tmp_path / G.STAMP).read_text().strip() == G._digest([mod])


#: the atlas subpackage's modules, each importing only from those before it
ATLAS = ("modes", "analysis", "points", "levels", "late", "outlook", "ladder", "run", "output",
         "__init__")


def _atlas_imports(module: str) -> set[str]:
    """The atlas modules ``module`` imports (``from .x import``, ``from . import x``)."""
    src = (Path(grainpipe.__file__).parent / "atlas" / f"{module}.py").read_text()
    out = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            out |= {node.module} if node.module else {a.name for a in node.names}
    return out


def test_the_atlas_modules_import_one_way():
    files = {p.stem for p in (Path(grainpipe.__file__).parent / "atlas").glob("*.py")}
    assert files == set(ATLAS), files ^ set(ATLAS)  # a new module takes its place here
    for i, module in enumerate(ATLAS):
        later = _atlas_imports(module) - set(ATLAS[:i])
        assert not later, f"atlas.{module} imports {sorted(later)}, which come after it"


def test_the_atlas_import_check_sees_an_import_against_the_flow(tmp_path, monkeypatch):
    fake = tmp_path / "grainpipe"
    (fake / "atlas").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "atlas" / "modes.py").write_text("from . import run\nfrom .ladder import x\n")
    monkeypatch.setattr(grainpipe, "__file__", str(fake / "__init__.py"))
    assert _atlas_imports("modes") == {"run", "ladder"}
