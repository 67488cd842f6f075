"""The physics seam of the kernel: the free-flight law, the collision time of a pair and
the collision rule, as small functions inlined at every site that needs them (numba
only). A new flight law or collision law is a change here (and its test), not at the
seven places of the event loop, the rebase and the samplers that use them.

The paper's model: every grain falls freely under the common gravity ``g``, so a pair's
gap closes linearly in time; a collision restitutes the relative velocity by ``mu`` and
the pair's centre-of-mass velocity by ``nu`` (eq. 1), and the TC model regularises a
collision within ``t_c`` of either grain's previous one.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def flight_x(x, v, dt, g):
    """Position after a free flight of ``dt`` from ``x`` with velocity ``v``."""
    return x + dt * (v - 0.5 * g * dt)


@njit(cache=True, inline="always")
def flight_v(v, dt, g):
    """Velocity after a free flight of ``dt``."""
    return v - g * dt


@njit(cache=True, inline="always")
def flight_dp(N, g, dt):
    """Decrease of the total momentum ``sum_i v_i`` of ``N`` grains in a free flight of
    ``dt``."""
    return N * g * dt


@njit(cache=True, inline="always")
def flight_ds2(p, N, g, dt):
    """Change of ``sum_i v_i**2`` of ``N`` grains of total momentum ``p`` in a free flight
    of ``dt``."""
    return dt * (N * g * g * dt - 2.0 * g * p)


@njit(cache=True, inline="always")
def meeting_time(t, gap, w):
    """Time at which a gap ``gap`` (at time ``t``) closes when it changes at the rate
    ``w`` (the upper grain's velocity minus the lower one's): ``inf`` if it does not
    close, ``t`` if it is closed already."""
    if w >= 0.0:
        return np.inf
    if gap <= 0.0:
        return t
    return t + gap / (-w)


@njit(cache=True, inline="always")
def collide(va, vb, mu, nu):
    """Post-collision velocities of the upper grain ``a`` and the lower grain ``b``.

    The paper's eq. (1): ``v_a' = (nu-mu)/2 v_a + (nu+mu)/2 v_b`` and
    ``v_b' = (nu+mu)/2 v_a + (nu-mu)/2 v_b``, evaluated as centre-of-mass velocity times
    ``nu`` plus / minus half the relative velocity times ``-mu``. For approaching grains
    (``v_a < v_b``) this guarantees ``v_a' >= v_b'`` in floating point (rounding is
    monotone), so the pair never re-collides through round-off.
    """
    cm = 0.5 * nu * (va + vb)
    h = 0.5 * mu * (vb - va)
    return cm + h, cm - h



@njit(cache=True, inline="always")
def regularised(fast, mu, nu, keeps_nu):
    """The restitution coefficients of a collision: ``(mu, nu)``, or for a ``fast`` one
    (within ``t_c`` of either grain's previous collision, the TC model) ``(1, 1)``, or
    ``(1, nu)`` when the rule ``keeps_nu``."""
    if fast:
        return 1.0, (nu if keeps_nu else 1.0)
    return mu, nu
