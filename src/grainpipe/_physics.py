"""The physics seam of the kernel: the free-flight law, the collision time of a pair and
the collision rule, as small functions inlined at every site that needs them (numba
only). A new flight law or collision law is a change here (and its test), not at the
seven places of the event loop, the rebase and the samplers that use them.

The paper's model: every grain falls freely under the common gravity ``g``, so a pair's
gap closes linearly in time; a collision restitutes the relative velocity by ``mu`` and
the pair's centre-of-mass velocity by ``nu`` (eq. 1), and the TC model regularises a
collision within ``t_c`` of either grain's previous one.

Beyond it, ``mu`` and ``nu`` may each follow a law of the impact speed
(:func:`restitution`, chosen at compile time by an integer literal, so that every
combination of laws is its own machine code and the constant law compiles to exactly the
paper's model). A new law is one function here, one code in :mod:`grainpipe._layout`, one
entry in :mod:`grainpipe.laws` and its test.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from ._layout import DRAG, LAW_MCNAMARA, LAW_VISCOELASTIC, MASSES, NLAWS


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
def collide_masses(va, vb, mu, nu, ma, mb):
    """:func:`collide` for grains of masses ``ma`` (upper) and ``mb`` (lower): the
    relative velocity is restituted by ``mu`` and the mass-weighted centre-of-mass
    velocity reduced by ``nu``, ``v_a' - v_b' = -mu (v_a - v_b)``,
    ``ma v_a' + mb v_b' = nu (ma v_a + mb v_b)``. Equal masses give eq. (1)."""
    M = ma + mb
    cm = nu * ((ma * va + mb * vb) / M)
    h = mu * (vb - va)
    return cm + h * (mb / M), cm - h * (ma / M)


@njit(cache=True, inline="always")
def has_drag(variant):
    """Whether the physics ``variant`` has linear air drag."""
    return (variant // DRAG) % 2 == 1


@njit(cache=True, inline="always")
def has_masses(variant):
    """Whether the physics ``variant`` has unequal masses."""
    return variant >= MASSES


@njit(cache=True, inline="always")
def regularised(fast, mu, nu, keeps_nu):
    """The restitution coefficients of a collision: ``(mu, nu)``, or for a ``fast`` one
    (within ``t_c`` of either grain's previous collision, the TC model) ``(1, 1)``, or
    ``(1, nu)`` when the rule ``keeps_nu``."""
    if fast:
        return 1.0, (nu if keeps_nu else 1.0)
    return mu, nu


@njit(cache=True, inline="always")
def law_mcnamara(e0, speed, v0):
    """McNamara & Falcon (PRE 71, 031302, 2005): ``e(v) = 1 - (1 - e0)
    (v / v0)**(3/4)`` below the speed ``v0``, ``e0`` above it."""
    if speed >= v0:
        return e0
    return 1.0 - (1.0 - e0) * (speed / v0) ** 0.75


# Pade approximant of the viscoelastic series eps = 1 - C1 x^2 + C2 x^4 + ... of Schwager &
# Poeschel (PRE 78, 051304, 2008), x = sqrt(beta) v^(1/10): eps = (1 + A1 x) / (1 + A1 x +
# B2 x^2 + B3 x^3 + B4 x^4); it reproduces C1 = 1.15344 and C2 = 0.79826 (tests/test_laws.py)
VE_A1 = 0.501086
VE_B2 = 1.15345
VE_B3 = 0.577977
VE_B4 = 0.532178


@njit(cache=True, inline="always")
def law_viscoelastic(e, speed, sqrt_beta):
    """Viscoelastic spheres (Schwager & Poeschel 2008): ``eps(v)``, falling from 1 at
    ``v = 0`` to 0 as ``v -> inf``, with ``x = sqrt_beta * v**(1/10)`` (``e`` unused: the
    law is fixed by ``beta``)."""
    x = sqrt_beta * speed ** 0.1
    x2 = x * x
    num = 1.0 + VE_A1 * x
    return num / (num + x2 * (VE_B2 + x * VE_B3 + x2 * VE_B4))


@njit(cache=True, inline="always")
def restitution(kind, e, speed, c):
    """The restitution coefficient of a collision at impact speed ``speed`` under the
    law ``kind`` (:data:`grainpipe._layout.LAW_CONSTANT`: ``e``; ``LAW_MCNAMARA``:
    :func:`law_mcnamara` with ``e0 = e``, ``v0 = c``; ``LAW_VISCOELASTIC``:
    :func:`law_viscoelastic` with ``sqrt(beta) = c``). ``kind`` is a compile-time
    literal, so only one branch is compiled."""
    if kind == LAW_MCNAMARA:
        return law_mcnamara(e, speed, c)
    if kind == LAW_VISCOELASTIC:
        return law_viscoelastic(e, speed, c)
    return e


# ---------------------------------------------------------------------------- linear drag
# dv/dt = -g - gamma (v - u): v(t) = v0 e^-z + (gamma u - g) t phi1(z) and
# x(t) = x0 + v0 t phi1(z) + (gamma u - g) t^2 phi2(z), z = gamma t, with
# phi1(z) = (1 - e^-z) / z and phi2(z) = (z - 1 + e^-z) / z^2 (1 and 1/2 at z = 0), so that
# gamma -> 0 is today's free fall, continuously. The gap of a pair evolves as
# dx0 + dv0 t phi1(gamma t): gravity and drag act alike on both grains.


@njit(cache=True, inline="always")
def phi1(z):
    """``(1 - exp(-z)) / z``, accurate for every ``z >= 0`` (1 at 0)."""
    if z < 1e-5:
        return 1.0 - z * (0.5 - z / 6.0)
    return -math.expm1(-z) / z


# 1 / (k + 2)! for k = 0 .. 12: the Taylor coefficients of phi2
_PHI2 = tuple(1.0 / math.factorial(k + 2) for k in range(13))


@njit(cache=True, inline="always")
def phi2(z):
    """``(z - 1 + exp(-z)) / z**2``, accurate for every ``z >= 0`` (1/2 at 0): its Taylor
    series ``sum_k (-z)**k / (k + 2)!`` to ``k = 12`` below 0.1 (truncation below 1e-25),
    the closed form above (rounding below 2 eps / z)."""
    if z < 0.1:
        s = _PHI2[12]
        for k in range(11, -1, -1):
            s = s * (-z) + _PHI2[k]
        return s
    return (z + math.expm1(-z)) / (z * z)


@njit(cache=True, inline="always")
def drag_x(x, v, dt, g, gam, u):
    """Position after a flight of ``dt`` under gravity ``g`` and linear drag ``gam``
    towards the air velocity ``u``."""
    z = gam * dt
    return x + dt * (v * phi1(z) + (gam * u - g) * dt * phi2(z))


@njit(cache=True, inline="always")
def drag_v(v, dt, g, gam, u):
    """Velocity after a flight of ``dt`` under gravity and linear drag."""
    z = gam * dt
    # e^-z as 1 + expm1(-z): the same call as phi1's and phi2's, so that LLVM computes it
    # once for a grain's position and velocity (a prediction needs both)
    return v * (1.0 + math.expm1(-z)) + (gam * u - g) * dt * phi1(z)


@njit(cache=True, inline="always")
def drag_dp(p, N, dt, g, gam, u):
    """Decrease of ``p = sum_i v_i`` of ``N`` grains in a flight of ``dt`` under gravity
    and linear drag (each ``v_i`` maps to ``v_i e + k``)."""
    z = gam * dt
    return p * -math.expm1(-z) - N * ((gam * u - g) * dt * phi1(z))


@njit(cache=True, inline="always")
def drag_ds2(p, s2, N, dt, g, gam, u):
    """Change of ``s2 = sum_i v_i**2`` of ``N`` grains of total momentum ``p`` in a flight
    of ``dt`` under gravity and linear drag."""
    z = gam * dt
    e = 1.0 + math.expm1(-z)
    k = (gam * u - g) * dt * phi1(z)
    return math.expm1(-2.0 * z) * s2 + 2.0 * e * k * p + N * k * k


@njit(cache=True, inline="always")
def drag_meeting_time(t, gap, w, gam):
    """:func:`meeting_time` under linear drag: the relative velocity decays as
    ``w e^(-gam s)``, so the gap closes at ``s = -log1p(-gam D) / gam`` with
    ``D = gap / (-w)`` if ``gam D < 1``, never otherwise."""
    if w >= 0.0:
        return np.inf
    if gap <= 0.0:
        return t
    y = gam * (gap / (-w))
    if y >= 1.0:
        return np.inf
    return t - math.log1p(-y) / gam


# ------------------------------------------------------------- the variant's flight law
# ``variant`` is a compile-time literal of the event loop (grainpipe._kernel.variant). These
# four are resolved while numba types the call: for a literal variant the implementation
# is chosen then (free fall below DRAG, so the paper's model compiles to the functions
# above, with no branch); for a runtime variant (functions called from Python) it branches.


def _chosen(variant, free, drag, both):
    """The implementation of a flight function for the numba type of ``variant``."""
    if isinstance(variant, types.IntegerLiteral):
        return drag if has_drag.py_func(variant.literal_value) else free
    if isinstance(variant, types.Integer):
        return both
    return None


def fly_x(variant, x, v, dt, g, gam, u):
    """Position after a flight of ``dt`` in the physics ``variant`` (numba only)."""
    raise NotImplementedError("fly_x is compiled by numba only")


def fly_v(variant, v, dt, g, gam, u):
    """Velocity after a flight of ``dt`` in the physics ``variant`` (numba only)."""
    raise NotImplementedError("fly_v is compiled by numba only")


def fly_dp(variant, p, N, dt, g, gam, u):
    """Decrease of ``p = sum v`` of ``N`` grains in a flight of ``dt`` in the physics
    ``variant`` (numba only)."""
    raise NotImplementedError("fly_dp is compiled by numba only")


def fly_ds2(variant, p, s2, N, dt, g, gam, u):
    """Change of ``s2 = sum v**2`` of ``N`` grains of total momentum ``p`` in a flight of
    ``dt`` in the physics ``variant`` (numba only)."""
    raise NotImplementedError("fly_ds2 is compiled by numba only")


def meet(variant, t, gap, w, gam):
    """Time at which a gap closes in the physics ``variant`` (numba only)."""
    raise NotImplementedError("meet is compiled by numba only")


# the runtime choice (a variant that is not a literal), as plain functions: a branch inlined
# by an overload trips numba's SSA checks


@njit(cache=True)
def _fly_x_rt(variant, x, v, dt, g, gam, u):
    if has_drag(variant):
        return drag_x(x, v, dt, g, gam, u)
    return flight_x(x, v, dt, g)


@njit(cache=True)
def _fly_v_rt(variant, v, dt, g, gam, u):
    if has_drag(variant):
        return drag_v(v, dt, g, gam, u)
    return flight_v(v, dt, g)


@njit(cache=True)
def _fly_dp_rt(variant, p, N, dt, g, gam, u):
    if has_drag(variant):
        return drag_dp(p, N, dt, g, gam, u)
    return flight_dp(N, g, dt)


@njit(cache=True)
def _fly_ds2_rt(variant, p, s2, N, dt, g, gam, u):
    if has_drag(variant):
        return drag_ds2(p, s2, N, dt, g, gam, u)
    return flight_ds2(p, N, g, dt)


@njit(cache=True)
def _meet_rt(variant, t, gap, w, gam):
    if has_drag(variant):
        return drag_meeting_time(t, gap, w, gam)
    return meeting_time(t, gap, w)


@overload(fly_x)
def _fly_x(variant, x, v, dt, g, gam, u):
    def free(variant, x, v, dt, g, gam, u):
        return flight_x(x, v, dt, g)

    def drag(variant, x, v, dt, g, gam, u):
        return drag_x(x, v, dt, g, gam, u)

    def both(variant, x, v, dt, g, gam, u):
        return _fly_x_rt(variant, x, v, dt, g, gam, u)

    return _chosen(variant, free, drag, both)


@overload(fly_v)
def _fly_v(variant, v, dt, g, gam, u):
    def free(variant, v, dt, g, gam, u):
        return flight_v(v, dt, g)

    def drag(variant, v, dt, g, gam, u):
        return drag_v(v, dt, g, gam, u)

    def both(variant, v, dt, g, gam, u):
        return _fly_v_rt(variant, v, dt, g, gam, u)

    return _chosen(variant, free, drag, both)


@overload(fly_dp)
def _fly_dp(variant, p, N, dt, g, gam, u):
    def free(variant, p, N, dt, g, gam, u):
        return flight_dp(N, g, dt)

    def drag(variant, p, N, dt, g, gam, u):
        return drag_dp(p, N, dt, g, gam, u)

    def both(variant, p, N, dt, g, gam, u):
        return _fly_dp_rt(variant, p, N, dt, g, gam, u)

    return _chosen(variant, free, drag, both)


@overload(fly_ds2)
def _fly_ds2(variant, p, s2, N, dt, g, gam, u):
    def free(variant, p, s2, N, dt, g, gam, u):
        return flight_ds2(p, N, g, dt)

    def drag(variant, p, s2, N, dt, g, gam, u):
        return drag_ds2(p, s2, N, dt, g, gam, u)

    def both(variant, p, s2, N, dt, g, gam, u):
        return _fly_ds2_rt(variant, p, s2, N, dt, g, gam, u)

    return _chosen(variant, free, drag, both)


@overload(meet)
def _meet(variant, t, gap, w, gam):
    def free(variant, t, gap, w, gam):
        return meeting_time(t, gap, w)

    def drag(variant, t, gap, w, gam):
        return drag_meeting_time(t, gap, w, gam)

    def both(variant, t, gap, w, gam):
        return _meet_rt(variant, t, gap, w, gam)

    return _chosen(variant, free, drag, both)


@njit(cache=True, inline="always")
def law_codes(variant):
    """The restitution laws (``LAW_*``) of ``mu`` and ``nu`` in ``variant``."""
    laws = variant % (NLAWS * NLAWS)
    return laws // NLAWS, laws % NLAWS
