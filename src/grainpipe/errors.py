"""Exceptions and warnings raised by grainpipe.

Every error a user can cause derives from :class:`GrainpipeError`, so that the command
line can turn it into a one-line message and exit status 2 instead of a traceback.
"""

from __future__ import annotations


class GrainpipeError(Exception):
    """Base class of all grainpipe errors."""


class ParameterError(GrainpipeError, ValueError):
    """A parameter is out of range, of the wrong type, or inconsistent with another."""


class ConfigError(ParameterError):
    """A configuration file cannot be read or holds unknown or invalid keys."""


class CheckpointError(GrainpipeError, OSError):
    """A checkpoint file is missing, damaged, foreign, or of an unsupported version."""


class SimulationError(GrainpipeError, RuntimeError):
    """The simulation left the range of double precision (e.g. time or positions overflowed)."""


class CollapseError(GrainpipeError, RuntimeError):
    """Inelastic collapse: collisions pile up without simulated time advancing.

    Attributes
    ----------
    time : float
        Simulated time at which the runaway sequence was detected.
    events : int
        Total number of collisions processed when it was detected.
    grains : tuple of int
        Indices of the grains involved in the most recent collisions.
    span : float
        Simulated time covered by the last ``block`` collisions.
    typical_span : float
        Mean simulated time covered by one block of ``block`` collisions before.
    block : int
        Number of collisions in one detection block.
    t_c : float
        TC-model duration in use (natural time units; 0: off).
    suggested_t_c : float
        A TC-model duration (natural time units) to try: about 1e-6 of the mean time
        between collisions so far, at least the package default when the TC model was
        off, and at least ten times the one in use when it was on (never at or below it).
    """

    def __init__(self, time: float, events: int, grains: tuple[int, ...], span: float,
                 typical_span: float, block: int, t_c: float = 0.0, time_unit: float = 1.0):
        from .params import DEFAULT_T_C

        self.time = time
        self.events = events
        self.grains = grains
        self.span = span
        self.typical_span = typical_span
        self.block = block
        self.t_c = t_c
        estimate = 1e-6 * typical_span / block / time_unit if typical_span > 0 else 0.0
        floor = 10.0 * t_c if t_c > 0 else DEFAULT_T_C
        self.suggested_t_c = _round_up(max(estimate, floor))
        shown = ", ".join(str(g) for g in grains[:12]) + (", ..." if len(grains) > 12 else "")
        head = (f"inelastic collapse at t={time:.17g} after {events} collisions: the last "
                f"{block} collisions spanned {span:.3g} time units (typical "
                f"{typical_span:.3g}); grains involved: {shown}. ")
        if t_c > 0:
            advice = (f"This happened with the TC model on (t_c = {t_c:g} natural time "
                      f"units): a longer t_c bounds the collision rate further, e.g. --t-c "
                      f"{self.suggested_t_c:g} (Params(t_c={self.suggested_t_c:g})), at the "
                      "cost of regularising more collisions")
        else:
            advice = (f"Enable the TC model, which regularises a collision within t_c of "
                      f"either grain's previous one, e.g. --t-c {self.suggested_t_c:g} "
                      f"(Params(t_c={self.suggested_t_c:g}); t_c in natural time units "
                      "1/sqrt(rho g))")
        super().__init__(head + advice)


def _round_up(x: float) -> float:
    """``x`` rounded up to one significant digit (``1.3e-9 -> 2e-9``)."""
    import math

    e = math.floor(math.log10(x))
    m = math.ceil(round(x / 10.0**e, 9))
    return float(f"{m}e{e}") if m < 10 else float(f"1e{e + 1}")


class GrainpipeWarning(UserWarning):
    """Warning about parameters that are allowed but physically questionable."""
