"""Shared test set-up for the unit tests (``tests/``), the validation suite
(``validation/``) and the doctests (``src/grainpipe``): a deterministic hypothesis profile,
and the ``validation`` marker on every test of the validation suite (``-m "not
validation"`` runs the others only). ``tests/`` is on the import path through
``pythonpath`` in pyproject.toml, for ``wave_reference``."""

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "grainpipe", derandomize=True, deadline=None, max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("grainpipe")


#: tests that need the same compiled kernel variants, run in one xdist worker
#: (``--dist loadgroup``) so that each variant is compiled once, not once per worker at the
#: same time (measured: 138-151 s against 157-172 s with work stealing, fresh caches)
COMPILE_GROUPS = {
    "tests/test_laws.py": "laws",
    "tests/test_drag.py": "drag_masses",
    "tests/test_masses.py": "drag_masses",
    "tests/test_ensemble.py": "ensemble",
    "src/grainpipe/ensemble.py": "ensemble",
    "tests/test_closed.py": "closed",
    "tests/test_tutorials.py::test_tutorial_runs[05_closed_pipe]": "closed",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "/validation/" in str(item.fspath):
            item.add_marker(pytest.mark.validation)
        for prefix, group in COMPILE_GROUPS.items():
            if item.nodeid.startswith(prefix):
                item.add_marker(pytest.mark.xdist_group(group))
                break
