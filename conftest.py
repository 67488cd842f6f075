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


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "/validation/" in str(item.fspath):
            item.add_marker(pytest.mark.validation)
