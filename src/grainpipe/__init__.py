"""grainpipe: exact event-driven simulation of gravity-driven granular flow in narrow pipes.

The model is the one-dimensional, two-restitution-coefficient model of Ellingsen,
Gjerden, Grøva & Hansen (density waves in granular pipe flow).
"""

from ._version import __version__
from .closed import ClosedPipe
from .ensemble import Ensemble
from .errors import (
    CheckpointError,
    CollapseError,
    ConfigError,
    GrainpipeError,
    GrainpipeWarning,
    ParameterError,
    SimulationError,
)
from .params import Constant, Given, Normal, Params, Uniform, initial_state
from .simulation import EventLog, Simulation

__all__ = [
    "CheckpointError",
    "ClosedPipe",
    "CollapseError",
    "ConfigError",
    "Constant",
    "Ensemble",
    "EventLog",
    "Given",
    "GrainpipeError",
    "GrainpipeWarning",
    "Normal",
    "ParameterError",
    "Params",
    "Simulation",
    "SimulationError",
    "Uniform",
    "__version__",
    "initial_state",
]
