"""Identification and tracking experiments (thesis sections 3 and 4.3). Pure apart from reading files.

- :class:`Experiment`: one ``configs/experiments/*.yaml`` file: axis, channel, injection point
  (output stage or reference), excitation signal, amplitude per output stage, settle/recover
  hover holds, safety-limit overrides;
- :func:`load_experiment` (by catalogue name or path), :func:`catalogue`;
- :class:`Sequencer`: settle -> excite -> recover -> done, the reference and injection per tick.
"""

from .experiment import AXES, CHANNELS, INJECTIONS, OUTPUT_STAGES, TRIMS, Experiment
from .loader import catalogue, experiment_from_dict, experiment_names, load_experiment
from .sequencer import (
    BOUNDARY_TOL_S,
    ZERO_INJECTION,
    ZERO_REFERENCE,
    Injection,
    Phase,
    Reference,
    Sequencer,
    SequencerState,
    Tick,
)

__all__ = [
    "AXES",
    "BOUNDARY_TOL_S",
    "CHANNELS",
    "INJECTIONS",
    "OUTPUT_STAGES",
    "TRIMS",
    "ZERO_INJECTION",
    "ZERO_REFERENCE",
    "Experiment",
    "Injection",
    "Phase",
    "Reference",
    "Sequencer",
    "SequencerState",
    "Tick",
    "catalogue",
    "experiment_from_dict",
    "experiment_names",
    "load_experiment",
]
