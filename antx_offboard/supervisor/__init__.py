"""The flight policy, pure: which phase the flight is in, which law flies, the reactions to
safety events and to the loss-of-control guard, the hold point, the abort timer, the outcome
and land-or-not. Shaped like PX4's failsafe framework (commander/failsafe/framework.h): the
ordered :class:`~antx_offboard.safety.Action`, one ``step(now, inputs) -> Decision`` per tick
with time as an argument, scenario tests that advance time (tests/test_supervisor.py).

The daemon (runtime/daemon.py) keeps only I/O: it builds the inputs from its telemetry cache,
runs the law the decision names, sends, logs, and carries out hand-back and landing.
"""

from .policy import (
    OUTCOME_EXIT,
    Decision,
    FlightPhase,
    Inputs,
    Law,
    Outcome,
    PolicyConfig,
    Supervisor,
    SupervisorEvent,
    guard_sample,
)

__all__ = [
    "OUTCOME_EXIT",
    "Decision",
    "FlightPhase",
    "Inputs",
    "Law",
    "Outcome",
    "PolicyConfig",
    "Supervisor",
    "SupervisorEvent",
    "guard_sample",
]
