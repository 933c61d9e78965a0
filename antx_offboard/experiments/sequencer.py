"""The experiment phase sequencer: settle -> excite -> recover -> done. Pure.

No clock, no mutable state: time is an argument and the sequencer's state is a frozen
:class:`SequencerState` passed in and handed back inside each :class:`Tick`, so any tick can be
replayed from the state it started from::

    seq = Sequencer(experiment, "rates")
    state = seq.start(t0)                 # SETTLE begins at t0
    tick = seq.step(state, t)             # every control tick
    state = tick.state
    ...
    state = seq.abort(state, t)           # safety said HOLD: zero excitation from now on

Phases start at fixed offsets from ``t0``: SETTLE at 0, EXCITE at ``settle_s``, RECOVER at
``settle_s + excite_s``, DONE at ``total_s``; each boundary belongs to the phase that starts
there (within :data:`BOUNDARY_TOL_S`, so float time sums land on the right side). Phases never
go backwards, even if ``t`` does; ABORTED and DONE are final. Outside EXCITE the reference and
the injection are zero (hover hold around the trim).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Callable

from ..errors import ConfigError
from ..excitation import Sweep
from .experiment import OUTPUT_STAGES, Experiment
from ..control.types import Injection, Reference, new_injection, new_reference

__all__ = ["BOUNDARY_TOL_S", "ZERO_INJECTION", "ZERO_REFERENCE", "Injection", "Phase", "Reference",
           "Sequencer", "SequencerState", "Tick"]

#: Phase boundaries are taken this much early [s] (1 ns), against float round-off in ``t - t0``.
BOUNDARY_TOL_S = 1e-9


class Phase(StrEnum):
    IDLE = "idle"
    SETTLE = "settle"
    EXCITE = "excite"
    RECOVER = "recover"
    DONE = "done"
    ABORTED = "aborted"

    @property
    def active(self) -> bool:
        """True while the experiment runs (settle, excite, recover)."""
        return self in (Phase.SETTLE, Phase.EXCITE, Phase.RECOVER)

    @property
    def final(self) -> bool:
        return self in (Phase.DONE, Phase.ABORTED)


_ORDER = {Phase.IDLE: 0, Phase.SETTLE: 1, Phase.EXCITE: 2, Phase.RECOVER: 3, Phase.DONE: 4,
          Phase.ABORTED: 5}
# Enum member access goes through the metaclass; the tick path uses plain module globals.
_IDLE, _SETTLE, _EXCITE, _RECOVER, _DONE, _ABORTED = (
    Phase.IDLE, Phase.SETTLE, Phase.EXCITE, Phase.RECOVER, Phase.DONE, Phase.ABORTED)


# Reference and Injection are the controller's input types (one definition, in control/types.py).


ZERO_REFERENCE = Reference()
ZERO_INJECTION = Injection()


@dataclass(frozen=True)
class SequencerState:
    """Everything the sequencer remembers between ticks.

    ``phase``: current phase; ``start_s``: time SETTLE began (None before :meth:`Sequencer.start`);
    ``reported``: phase of the last tick (so :attr:`Tick.changed` is true exactly once per
    change); ``abort_s``/``aborted_in``: when and in which phase an abort happened.
    """

    phase: Phase = Phase.IDLE
    start_s: float | None = None
    reported: Phase = Phase.IDLE
    abort_s: float | None = None
    aborted_in: Phase | None = None


# Not frozen, like control.types.ControllerStatus: built once per tick and only read after;
# a frozen dataclass's __init__ stores each field through object.__setattr__ (several times the
# cost of a slot store, bench/bench_control.py). Treat it as immutable.
@dataclass(slots=True)
class Tick:
    """What the experiment asks for at one control tick.

    ``phase_time_s``: time since the current phase began [s]; ``elapsed_s``: since SETTLE began;
    ``progress``: elapsed / total in [0, 1] (frozen at the abort time once aborted);
    ``changed``: the phase differs from the previous tick's. ``value``: the excitation signal's
    value this tick in injected units (0 outside EXCITE); ``frequency_hz``: a sweep's designed
    instantaneous frequency during EXCITE, else None.
    """

    phase: Phase
    phase_time_s: float
    elapsed_s: float
    progress: float
    reference: Reference
    injection: Injection
    state: SequencerState
    changed: bool
    value: float = 0.0
    frequency_hz: float | None = None


def _make_output(channel: str) -> Callable[[float], Reference | Injection]:
    # positional (u, v, w, yaw_offset) and (roll, pitch, yaw, thrust): built every tick
    # (state.fast_new: a third of the cost of the records' __init__)
    return {
        "u": lambda x: new_reference(x, 0.0, 0.0, 0.0),
        "v": lambda x: new_reference(0.0, x, 0.0, 0.0),
        "w": lambda x: new_reference(0.0, 0.0, x, 0.0),
        "yaw_angle": lambda x: new_reference(0.0, 0.0, 0.0, x),
        "roll": lambda x: new_injection(x, 0.0, 0.0, 0.0),
        "pitch": lambda x: new_injection(0.0, x, 0.0, 0.0),
        "yaw": lambda x: new_injection(0.0, 0.0, x, 0.0),
        "thrust": lambda x: new_injection(0.0, 0.0, 0.0, x),
    }[channel]


def _check_time(t_s: float) -> float:
    t = float(t_s)
    if not math.isfinite(t):
        raise ValueError(f"sequencer time must be finite, got {t_s!r}")
    return t


class Sequencer:
    """Phase logic of one experiment for one output stage (``"rates"`` or ``"torque"``)."""

    __slots__ = ("experiment", "output_stage", "signal", "_t_excite", "_t_recover", "_t_done",
                 "_make", "_is_reference", "_sweep", "_value_of", "_frequency_of")

    def __init__(self, experiment: Experiment, output_stage: str) -> None:
        if output_stage not in OUTPUT_STAGES:
            raise ConfigError(f"output stage {output_stage!r} is not one of {', '.join(OUTPUT_STAGES)}")
        self.experiment = experiment
        self.output_stage = output_stage
        #: the excitation signal at this stage's amplitude
        self.signal = experiment.signal_for(output_stage)
        self._t_excite = experiment.settle_s
        self._t_recover = experiment.settle_s + experiment.excite_s
        self._t_done = experiment.total_s
        self._make = _make_output(experiment.channel)
        self._is_reference = experiment.injection == "reference"
        self._sweep = self.signal if isinstance(self.signal, Sweep) else None
        # the signal's value and a sweep's frequency as plain functions of (signal, t): calling
        # the instance goes through its type's __call__ slot, dearer than the function itself
        self._value_of = type(self.signal).__call__
        self._frequency_of = type(self._sweep).frequency_hz if self._sweep is not None else None

    @property
    def total_s(self) -> float:
        return self._t_done

    def phase_start_s(self, phase: Phase) -> float:
        """Offset of ``phase``'s start from the experiment start [s] (active phases and DONE)."""
        return {Phase.SETTLE: 0.0, Phase.EXCITE: self._t_excite, Phase.RECOVER: self._t_recover,
                Phase.DONE: self._t_done}[phase]

    # -- state transitions -------------------------------------------------------------
    @staticmethod
    def initial() -> SequencerState:
        """The state before the experiment starts (IDLE)."""
        return SequencerState()

    def start(self, t_s: float) -> SequencerState:
        """Start the experiment at ``t_s``: SETTLE begins. The next tick reports the change."""
        return SequencerState(phase=Phase.SETTLE, start_s=_check_time(t_s), reported=Phase.IDLE)

    def abort(self, state: SequencerState, t_s: float) -> SequencerState:
        """Abort at ``t_s``: ABORTED from now on, zero reference and injection.

        A finished (DONE) or already aborted experiment is returned unchanged."""
        t = _check_time(t_s)
        if state.phase.final:
            return state
        return replace(state, phase=Phase.ABORTED, abort_s=t, aborted_in=state.phase)

    def phase_at(self, elapsed_s: float) -> Phase:
        """Phase at ``elapsed_s`` after the start, by the schedule alone."""
        e = elapsed_s + BOUNDARY_TOL_S
        if e < self._t_excite:
            return _SETTLE
        if e < self._t_recover:
            return _EXCITE
        if e < self._t_done:
            return _RECOVER
        return _DONE

    # -- the tick ----------------------------------------------------------------------
    def step(self, state: SequencerState, t_s: float) -> Tick:
        """The reference and injection at time ``t_s`` [s], and the state for the next tick."""
        t = t_s if type(t_s) is float else float(t_s)
        if t - t != 0.0:   # not math.isfinite(t): inf - inf and nan - nan are nan
            raise ValueError(f"sequencer time must be finite, got {t_s!r}")
        phase = state.phase
        start = state.start_s
        if phase is _IDLE or start is None:
            new = state if state.reported is phase else replace(state, reported=phase)
            return Tick(phase, 0.0, 0.0, 0.0, ZERO_REFERENCE, ZERO_INJECTION, new,
                        state.reported is not phase)
        elapsed = t - start if t > start else 0.0
        if phase is _ABORTED:
            at = state.abort_s if state.abort_s is not None else t
            phase_time = t - at if t > at else 0.0
            progress = min(1.0, max(0.0, (at - start) / self._t_done))
            new = state if state.reported is phase else replace(state, reported=phase)
            return Tick(phase, phase_time, elapsed, progress, ZERO_REFERENCE, ZERO_INJECTION, new,
                        state.reported is not phase)

        e = elapsed + BOUNDARY_TOL_S   # phase_at(elapsed), expanded
        if e < self._t_excite:
            scheduled = _SETTLE
        elif e < self._t_recover:
            scheduled = _EXCITE
        elif e < self._t_done:
            scheduled = _RECOVER
        else:
            scheduled = _DONE
        if scheduled is not phase and _ORDER[scheduled] < _ORDER[phase]:
            scheduled = phase  # time went backwards: stay where we were
        phase = scheduled
        changed = state.reported is not phase
        if phase is state.phase and not changed:
            new = state
        else:
            new = replace(state, phase=phase, reported=phase)
        if phase is _SETTLE:
            return Tick(phase, elapsed, elapsed, elapsed / self._t_done, ZERO_REFERENCE,
                        ZERO_INJECTION, new, changed)
        if phase is _EXCITE:
            pt = elapsed - self._t_excite
            if pt < 0.0:
                pt = 0.0
            value = self._value_of(self.signal, pt)
            out = self._make(value)
            freq = self._frequency_of(self._sweep, pt) if self._sweep is not None else None
            progress = elapsed / self._t_done
            if self._is_reference:
                return Tick(phase, pt, elapsed, progress, out, ZERO_INJECTION, new, changed, value, freq)  # type: ignore[arg-type]
            return Tick(phase, pt, elapsed, progress, ZERO_REFERENCE, out, new, changed, value, freq)  # type: ignore[arg-type]
        if phase is _RECOVER:
            pt = elapsed - self._t_recover
            return Tick(phase, pt if pt > 0.0 else 0.0, elapsed, min(1.0, elapsed / self._t_done),
                        ZERO_REFERENCE, ZERO_INJECTION, new, changed)
        pt = elapsed - self._t_done
        return Tick(phase, pt if pt > 0.0 else 0.0, elapsed, 1.0, ZERO_REFERENCE, ZERO_INJECTION,
                    new, changed)
