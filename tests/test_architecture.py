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
