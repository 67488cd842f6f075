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
    suggested_t_c : float
        A TC-model duration of about 1e-6 of the mean time between collisions so far.
    """

    def __init__(self, time: float, events: int, grains: tuple[int, ...], span: float,
                 typical_span: float, block: int):
        self.time = time
        self.events = events
        self.grains = grains
        self.span = span
        self.typical_span = typical_span
        self.block = block
        self.suggested_t_c = float(f"{1e-6 * typical_span / block:.0e}") if typical_span > 0 \
            else 1e-9
        shown = ", ".join(str(g) for g in grains[:12]) + (", ..." if len(grains) > 12 else "")
        super().__init__(
            f"inelastic collapse at t={time:.17g} after {events} collisions: the last {block} "
            f"collisions spanned {span:.3g} time units (typical {typical_span:.3g}); "
            f"grains involved: {shown}. Enable the TC model, which makes a collision within "
            f"t_c of either grain's previous one elastic, e.g. --tc {self.suggested_t_c:g} "
            f"(Params(t_c={self.suggested_t_c:g}))"
        )


class GrainpipeWarning(UserWarning):
    """Warning about parameters that are allowed but physically questionable."""
