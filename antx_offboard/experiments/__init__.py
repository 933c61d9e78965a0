"""Identification and tracking experiments (thesis sections 3 and 4.3). Pure: no I/O.

- :class:`Experiment`: one ``configs/experiments/*.yaml`` file: axis, channel, injection point
  (output stage or reference), excitation signal, amplitude per output stage, settle/recover
  hover holds, safety-limit overrides;
- :func:`experiment_from_dict`: a parsed experiment file, validated (the file itself is read by
  :func:`antx_offboard.files.load_experiment`, by catalogue name or path);
- :class:`Sequencer`: settle -> excite -> recover -> done, the reference and injection per tick.
"""

from .experiment import AXES, CHANNELS, INJECTIONS, OUTPUT_STAGES, TRIMS, Experiment
from .parse import experiment_from_dict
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
    "experiment_from_dict",
]
