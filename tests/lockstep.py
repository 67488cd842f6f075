"""The kernel against the pure-Python reference, collision by collision, for any physics of
``Params`` (restitution laws, drag, masses): before each collision the reference is loaded
with the kernel's state and must predict the same pair, at the same time, with the same
outcome (used by tests/test_laws.py, test_drag.py, test_masses.py)."""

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
