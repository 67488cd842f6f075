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


#: the event loop's variants most tests need, compiled into numba's cache before the xdist
#: workers get their first test (they start and collect meanwhile), in two processes side
#: by side: otherwise each worker (and the first subprocesses they start) compiles the
#: paper's loop at the same time (19 s each here, three times in a cold run: measured
#: 198 s cold against 162 s with that loop cached). Waiting in pytest_configure instead,
#: before the workers started, cost 191-212 s against 179 s (twenty-first session, cold).
#: The wave detector too: both workers compiled it at once (5 s of CPU each for
#: clusters_batch and link_batch, measured with numba's compile events); the lanes stay
#: about even (two kernel variants and the waves against three variants)
WARM_UP = r"""
import sys
from grainpipe import Params, Simulation
SPECS = {"paper": {}, "masses": {"masses": "uniform:0.5,2"},
         "mcnamara": {"mu": None, "mu_law": "mcnamara:0.5,0.1"},
         "laws": {"mu": None, "nu": None, "mu_law": "mcnamara:0.5,0.1",
                  "nu_law": "viscoelastic:0.9,0.1"},
         "drag": {"drag": "0.05"}}
for name in sys.argv[1:]:
    if name == "density":  # the structure factor's numba pass
        from grainpipe.density import structure_factor
        structure_factor([0.1, 0.2], 1.0, 2)
        continue
    if name == "waves":  # the wave detector's compiled search and links (10 s)
        from grainpipe.waves import WaveAnalysis
        sim = Simulation(Params(N=60, mu=0.5, nu=0.9, seed=1, t_c=1e-9)).run(5.0)
        WaveAnalysis().compute(sim, duration=5.0)
        continue
    sim = Simulation(Params(**{"N": 9, "mu": 0.5, "nu": 0.9, "seed": 1, "t_c": 1e-9,
                               **SPECS[name]}))
    sim.step(200)
    sim.sample(0.05, 20)
"""


def pytest_configure(config):
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        return
    import subprocess
    import sys
    import time

    procs = [subprocess.Popen([sys.executable, "-c", WARM_UP, *names])
             for names in (("paper", "waves", "masses", "density"),
                           ("mcnamara", "laws", "drag"))]
    config.stash[WARM_UP_PROCS] = (time.perf_counter(), procs)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """The controller waits for the warm-up here, before it hands out the first test: the
    workers start and collect meanwhile (a few seconds each, overlapping the warm-up's
    shorter lane). Returns None: xdist's own scheduler for ``--dist``."""
    import time

    if WARM_UP_PROCS in config.stash and WARM_UP_S not in config.stash:
        t0, procs = config.stash[WARM_UP_PROCS]
        codes = [p.wait() for p in procs]
        config.stash[WARM_UP_S] = (time.perf_counter() - t0, any(codes))
    return None


WARM_UP_PROCS = pytest.StashKey[tuple]()
WARM_UP_S = pytest.StashKey[tuple]()


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if WARM_UP_S in config.stash:
        s, failed = config.stash[WARM_UP_S]
        terminalreporter.write_line(
            f"kernel variants compiled ahead of the tests in {s:.1f} s (part of the session "
            "time, the workers started meanwhile)" + ("; the warm-up failed, the tests say why"
                                                     if failed else ""))


def pytest_unconfigure(config):
    if WARM_UP_PROCS in config.stash and WARM_UP_S not in config.stash:
        for p in config.stash[WARM_UP_PROCS][1]:  # the session ended before any test
            p.kill()
            p.wait()
