"""The validation suite: every test here is marked ``validation`` (``-m "not validation"``
runs the unit tests only)."""

import pytest


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "/validation/" in str(item.fspath):
            item.add_marker(pytest.mark.validation)
