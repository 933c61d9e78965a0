"""Safety interlocks (pure): ``evaluate(SafetyInput, SafetyLimits) -> Verdict``, never raises.

Shaped like PX4's failsafe framework: an :class:`Action` enum where the stronger action wins
(NONE < WARN < HOLD < HANDBACK < LAND < STOP), one evaluation per tick with time as an input,
and a :class:`Latch` the daemon carries so that an abort or hand-back never de-escalates.
See :mod:`antx_offboard.safety.interlocks` for every kind, its quantity, unit, limit, action
and the at-limit rule (strictly beyond the limit trips; equal does not).
"""

from .interlocks import (
    ACTION_OF_KIND,
    NOMINAL,
    Action,
    Event,
    SafetyInput,
    Verdict,
    evaluate,
    evaluate_in,
)
from .latch import Latch, latch, new_events
from .overrides import SOFT_HARD_PAIRS, apply_overrides

__all__ = [
    "ACTION_OF_KIND",
    "NOMINAL",
    "SOFT_HARD_PAIRS",
    "Action",
    "Event",
    "Latch",
    "SafetyInput",
    "Verdict",
    "apply_overrides",
    "evaluate",
    "evaluate_in",
    "latch",
    "new_events",
]
