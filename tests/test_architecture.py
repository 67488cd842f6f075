"""The kernel stays a numba-only module: no I/O, no high-level imports."""

import ast
from pathlib import Path

import pytest

import grainpipe

ALLOWED = {"__future__", "math", "numpy", "numba", "llvmlite"}  # llvmlite: numba's LLVM layer


@pytest.mark.parametrize("module", ["_kernel.py", "_wave_kernel.py"])
def test_kernel_imports_only_numeric_modules(module):
    src = Path(grainpipe.__file__).with_name(module).read_text()
    imported = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "the kernel must not import from the package"
            imported.add(node.module.split(".")[0])
    assert imported <= ALLOWED, imported - ALLOWED
