"""Layout of the kernel's state, named in one place: the indices of its scalar arrays
``fs`` and ``ic``, the engine parameters ``pf`` and ``pi``, the queue's shape and the
status codes. Plain integers (numba reads them as compile-time constants); the kernel
modules and :mod:`grainpipe.simulation` take them from here.
"""

from __future__ import annotations

import numpy as np

# float scalars ``fs``
F_TNOW = 0  # current local time
F_EPOCH_HI = 1  # absolute time of the local origin, high part
F_EPOCH_LO = 2  # ... low part (compensated sum)
F_MLOSS_HI = 3  # sum over collisions of (1 - nu_eff) (v_a + v_b), high part
F_MLOSS_LO = 4  # ... low part
F_BLOCK_T0 = 5  # absolute time at the start of the current collapse-detection block
F_SPAN_SUM = 6  # sum of the spans of completed blocks
F_TP = 7  # local time at which F_P and F_S2 hold
F_P = 8  # total momentum sum_i v_i at local time F_TP
F_S2 = 9  # sum_i v_i**2 at local time F_TP
F_SETTLED = 10  # the closed pipe (grainpipe._closed): absolute time the last grain rested
NF = 12

# model parameters ``pf`` and engine settings ``pi``, by name
PF_FIELDS = ("L", "g", "d", "mu", "nu", "t_c", "collapse_ratio", "mu_c", "nu_c", "gamma",
             "u_air")
PI_FIELDS = ("rebase_every", "collapse_block", "prefetch", "lookahead", "tc_rule")
(P_L, P_G, P_D, P_MU, P_NU, P_TC, P_RATIO, P_MU_C, P_NU_C, P_GAMMA,
 P_U) = (PF_FIELDS.index(n) for n in PF_FIELDS)
NPF = len(PF_FIELDS)
Q_REBASE, Q_BLOCK, Q_PREFETCH, Q_LOOKAHEAD, Q_TC_RULE = (PI_FIELDS.index(n) for n in PI_FIELDS)
NPI = len(PI_FIELDS)
TC_ELASTIC, TC_MU = 0, 1  # pi[Q_TC_RULE]: a fast collision gets mu = nu = 1, or mu = 1 only
# restitution laws of mu and nu (compile-time literals of the event loop; the law's
# parameter is pf[P_MU_C] / pf[P_NU_C]): the constant, McNamara & Falcon, viscoelastic
LAW_CONSTANT, LAW_MCNAMARA, LAW_VISCOELASTIC = 0, 1, 2
LAWS = ("constant", "mcnamara", "viscoelastic")
NLAWS = len(LAWS)
# the event loop's physics variant (grainpipe._kernel.variant): mu_law * NLAWS + nu_law,
# plus DRAG with linear air drag (pf[P_GAMMA] > 0, towards the air velocity pf[P_U]), plus
# MASSES with unequal grain masses (the event loop's array ``m``)
DRAG = NLAWS * NLAWS
MASSES = 2 * DRAG

# integer scalars ``ic``
I_EVENTS = 0  # collisions processed
I_SINCE_REBASE = 1  # collisions since the last rebase
I_SHIFTS = 2  # pipe lengths added to all positions so far
I_BLOCK_COUNT = 3  # collisions in the current collapse-detection block
I_BLOCKS = 4  # completed blocks
I_ELASTIC = 5  # collisions made elastic by the TC model
I_REBASES = 6  # number of rebases
I_RECENT = 7  # write position in the ``recent`` ring
NI = 8

B_SHIFT = 3
B = 1 << B_SHIFT  # branching of the event queue: 8 sibling times fill one 64-byte line
LOOKAHEAD_LEVELS = 2  # levels below the root that guess the event two ahead (prefetching)
RECENT = 32  # pairs of the most recent collisions kept for collapse diagnostics

# status codes returned by ``advance``
REACHED_TIME = 0
REACHED_MAX_EVENTS = 1
COLLAPSE = 2
NO_MORE_EVENTS = 3



def engine_floats(**values: float) -> np.ndarray:
    """``pf`` from its fields by name (:data:`PF_FIELDS`: ``L, g, d, mu, nu, t_c``
    (time units), ``collapse_ratio``, ``mu_c``, ``nu_c`` (the parameters of the
    restitution laws, :func:`grainpipe._physics.restitution`), ``gamma``, ``u_air`` (the
    linear drag and the air velocity))."""
    if set(values) != set(PF_FIELDS):
        raise ValueError(f"pf needs exactly {PF_FIELDS}, got {sorted(values)}")
    return np.array([float(values[n]) for n in PF_FIELDS])


def engine_ints(**values: int) -> np.ndarray:
    """``pi`` from its fields by name (:data:`PI_FIELDS`: ``rebase_every``,
    ``collapse_block``, ``prefetch`` (queue levels, 0: off), ``lookahead`` (0/1),
    ``tc_rule`` (``TC_ELASTIC`` or ``TC_MU``))."""
    if set(values) != set(PI_FIELDS):
        raise ValueError(f"pi needs exactly {PI_FIELDS}, got {sorted(values)}")
    return np.array([int(values[n]) for n in PI_FIELDS], dtype=np.int64)
