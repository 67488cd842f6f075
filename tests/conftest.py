"""Shared test set-up: deterministic hypothesis (``tests/`` is on the import path through
``pythonpath`` in pyproject.toml, for ``wave_reference``)."""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "grainpipe", derandomize=True, deadline=None, max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("grainpipe")
