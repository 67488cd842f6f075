"""The kernel against the pure-Python reference, collision by collision, for any physics of
``Params`` (restitution laws, drag, masses): before each collision the reference is loaded
with the kernel's state and must predict the same pair, at the same time, with the same
outcome (used by tests/test_laws.py, test_drag.py, test_masses.py; the closed pipe's by
tests/test_closed.py)."""

import numpy as np
import pytest

from grainpipe import Simulation
from grainpipe import _kernel as K
from grainpipe.reference import ReferenceSimulation


def lockstep(p, n, time_rel=1e-9):
    """Run ``n`` collisions of ``p`` in lock-step with the reference; returns the
    simulation and the number of collisions compared (fewer when no collision is left)."""
    sim = Simulation(p, collapse_block=10**9)
    laws = {name: law for name, law in (("mu_law", p.mu_law), ("nu_law", p.nu_law))
            if law.kind != "constant"}
    masses = sim.masses if sim.m.size else None
    for i in range(n):
        epoch = float(sim.fs[K.F_EPOCH_HI] + sim.fs[K.F_EPOCH_LO])
        ref = ReferenceSimulation(sim.unwrapped_positions, sim.velocities, p.L, p.g, p.mu,
                                  p.nu, p.d, t=sim.time, t_c=p.t_c_abs, tc_rule=p.tc_rule,
                                  tlast=sim.tlast + epoch, gamma=p.gamma_abs, u=p.u_abs,
                                  masses=masses, **laws)
        expected = ref.next_event()
        got = sim.record_events(1)
        if expected is None:
            assert len(got) == 0
            return sim, i
        t, j, _va, _vb = expected
        assert got.pair[0] == j, f"collision {i}"
        assert got.time[0] == pytest.approx(t, rel=time_rel, abs=1e-300)
        a = (j + 1) % p.N
        np.testing.assert_allclose(sim.velocities[[a, j]], [ref.v[a], ref.v[j]],
                                   rtol=1e-9, atol=1e-12)
    return sim, n


def lockstep_closed(p, n, **options):
    """:func:`lockstep` for the closed pipe (``p`` with a floor) against
    :class:`~grainpipe.reference.ReferenceClosedPipe`: every event's kind (collision or
    bounce), grain, time and outcome, and the grains at rest. Returns the pipe, the events
    compared and their counts by kind (``pair``, ``bounce``, ``rest``)."""
    from grainpipe import ClosedPipe
    from grainpipe.reference import ReferenceClosedPipe

    pipe = ClosedPipe(p, collapse_block=10**9, **options)
    floor = p.floor
    floor_law = (lambda s: floor.e) if floor.kind == "constant" else floor.law
    laws = {name: law for name, law in (("mu_law", p.mu_law), ("nu_law", p.nu_law))
            if law.kind != "constant"}
    masses = pipe.masses if pipe.m.size else None
    kinds = {"pair": 0, "bounce": 0, "rest": 0}
    for i in range(n):
        epoch = float(pipe.fs[K.F_EPOCH_HI] + pipe.fs[K.F_EPOCH_LO])
        ref = ReferenceClosedPipe(pipe.positions, pipe.velocities, p.g, p.mu, p.nu,
                                  floor_law, p.d, t=pipe.time, t_c=p.t_c_abs,
                                  rest=pipe.n_rest, tlast=pipe.tlast + epoch,
                                  tc_rule=p.tc_rule, masses=masses,
                                  h_rest=pipe.rest_height / p.rho, gamma=p.gamma_abs,
                                  u=p.u_abs, **laws)
        resting = ref.rest
        expected = ref.next_event()
        got = pipe.record_events(1)
        if expected is None:
            assert len(got) == 0 and pipe.settled
            return pipe, i, kinds
        t, j, _before, _after = expected
        assert got.pair[0] == j, f"event {i}"
        assert got.time[0] == pytest.approx(t, rel=1e-9, abs=1e-300)
        np.testing.assert_allclose(pipe.velocities, ref.v, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(pipe.positions, ref.x, rtol=1e-9, atol=1e-12)
        assert pipe.n_rest == ref.rest
        kinds["bounce" if j < 0 else "pair"] += 1
        kinds["rest"] += ref.rest - resting
    return pipe, n, kinds
