"""Latching and event de-duplication for the daemon: pure functions of the previous state.

* :func:`latch`: once HOLD or stronger has been reached in a run the action never weakens
  (the experiment stays aborted; once handed back, the daemon never streams again); it can
  still strengthen (HOLD -> HANDBACK -> LAND, anything -> STOP). NONE and WARN do not latch.
* :func:`new_events`: the events of a verdict whose kind is not in a given set of kinds.
* :class:`Latch`: both together as one frozen value the daemon carries from tick to tick;
  every kind is reported once per run (the first time it trips).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from .interlocks import Action, Event, Verdict

__all__ = ["Latch", "latch", "new_events"]

_NONE, _HOLD = Action.NONE, Action.HOLD


def latch(previous: Action, verdict: Verdict | Action) -> Action:
    """The action in force after this verdict, given the one in force before it.

    ``previous >= HOLD``: ``max(previous, verdict.action)``; otherwise ``verdict.action``.
    """
    current = verdict if isinstance(verdict, Action) else verdict.action
    if previous >= Action.HOLD and previous >= current:
        return previous
    return current


def new_events(prev_kinds: Collection[str], verdict: Verdict) -> tuple[Event, ...]:
    """The events of ``verdict`` whose kind is not in ``prev_kinds``, in verdict order.

    Pass the previous verdict's ``kinds`` for rising edges, or every kind reported so far in
    the run for "once per kind" (what :class:`Latch` does).
    """
    if not verdict.events:
        return ()
    return tuple(e for e in verdict.events if e.kind not in prev_kinds)


@dataclass(frozen=True, slots=True)
class Latch:
    """The safety state the daemon carries between ticks.

    Attributes
    ----------
    action : Action
        The action in force (latched per :func:`latch`).
    reported : frozenset[str]
        Every event kind reported so far in this run.
    changed : bool
        ``action`` changed on the last :meth:`update` (act on it: abort, hand back, ...).
    new : tuple[Event, ...]
        Events of the last verdict whose kind had not been reported before (log them, send
        STATUSTEXT, print them).
    """

    action: Action = Action.NONE
    reported: frozenset[str] = frozenset()
    changed: bool = False
    new: tuple[Event, ...] = ()

    def update(self, verdict: Verdict) -> "Latch":
        prev = self.action
        if (not verdict.events and verdict.action == _NONE and not self.changed and not self.new
                and (prev == _NONE or prev >= _HOLD)):
            return self  # a nominal tick with nothing in flight: what the general path returns
        action = latch(prev, verdict)
        fresh = new_events(self.reported, verdict)
        if not fresh and action == self.action and not self.changed and not self.new:
            return self  # nothing happened (the every-tick case): no allocation
        reported = self.reported.union(e.kind for e in fresh) if fresh else self.reported
        return Latch(action, reported, action != self.action, fresh)
