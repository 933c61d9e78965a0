"""The contract both control laws keep (the NDI :class:`~.ndi.Controller` and the PX4-like
:class:`~.baseline.BaselineController`): a tick that never raises, flags bad input and clamps dt.

``step(state, vehicle, ref, inj, dt, hold, excite) -> (state, ControlOutput)``; a non-finite
input or output, a negative dt or a bug in the law gives ``ControlOutput.finite = False`` with a
safe finite command (zero rates or torques, the last good thrust) and the state unchanged: the
caller treats it as a safety event (PX4 mc_rate_control replaces non-finite output the same way).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Generic, TypeVar

from ..state import VehicleState
from .types import ControlOutput, HoldPoint, Injection, RatesCommand, Reference, TorqueCommand

__all__ = ["DT_MAX_S", "DT_MIN_S", "ControlLaw", "clamp_dt", "inputs_finite"]

#: dt clamp [s] (PX4 mc_rate_control clamps to [0.2 ms, 20 ms]; we allow a slower loop).
DT_MIN_S = 2e-4
DT_MAX_S = 0.05

S = TypeVar("S")


def clamp_dt(dt: float) -> tuple[float, bool]:
    """``dt`` [s] clamped to [DT_MIN_S, DT_MAX_S], and whether it was clamped."""
    if dt < DT_MIN_S:
        return DT_MIN_S, True
    if dt > DT_MAX_S:
        return DT_MAX_S, True
    return dt, False


def inputs_finite(
    vehicle: VehicleState, ref: Reference, inj: Injection, hold: HoldPoint, dt: float
) -> bool:
    """True if every input the laws read is finite and dt >= 0 (one sum: cheap per tick; an
    overflowing sum counts as bad input)."""
    total = (
        vehicle.roll_rad + vehicle.pitch_rad + vehicle.yaw_rad
        + vehicle.p_rad_s + vehicle.q_rad_s + vehicle.r_rad_s
        + vehicle.vx_m_s + vehicle.vy_m_s + vehicle.vz_m_s
        + vehicle.x_m + vehicle.y_m + vehicle.z_m
        + ref.u_m_s + ref.v_m_s + ref.w_m_s + ref.yaw_offset_rad
        + inj.roll + inj.pitch + inj.yaw + inj.thrust
        + hold.x_m + hold.y_m + hold.z_m + hold.yaw_rad + dt
    )
    return math.isfinite(total) and dt >= 0.0


class ControlLaw(Generic[S]):
    """Base of the two laws: :meth:`step` around the subclass's ``_step``, and the fallback.

    Subclasses set ``hover_thrust``, ``_t_min``, ``_t_max`` (normalized thrust limits) and
    ``_torque`` (True if the output is a :class:`TorqueCommand`), and implement ``_step`` with
    the signature of :meth:`step` (it may assume nothing about its inputs' finiteness: it calls
    :func:`inputs_finite` and :meth:`_bad_input` itself, where it is cheapest).
    """

    hover_thrust: float
    _t_min: float
    _t_max: float
    _torque: bool = False

    def step(
        self,
        state: S,
        vehicle: VehicleState,
        ref: Reference,
        inj: Injection,
        dt: float,
        hold: HoldPoint,
        excite: bool = False,
    ) -> tuple[S, ControlOutput]:
        """One control tick of ``dt`` seconds. Never raises.

        ``excite``: True during the experiment's excitation phase (position feedback off).
        A non-finite input or output, or a negative dt, returns ``state`` unchanged and a
        ``ControlOutput`` with ``finite=False`` (see :class:`ControlOutput`).
        """
        try:
            return self._step(state, vehicle, ref, inj, dt, hold, excite)
        except Exception as exc:  # noqa: BLE001 - a bug must not kill the loop: flagged output
            return state, self._fault(state, f"controller exception: {type(exc).__name__}: {exc}")

    def _step(
        self, state: S, vehicle: VehicleState, ref: Reference, inj: Injection, dt: float,
        hold: HoldPoint, excite: bool,
    ) -> tuple[S, ControlOutput]:
        raise NotImplementedError

    def _fault(self, state: S, why: str) -> ControlOutput:
        """The flagged fallback: zero rates or torques, the last good thrust (else hover)."""
        t = getattr(state, "last_thrust", math.nan)
        if not (math.isfinite(t) and self._t_min <= t <= self._t_max):
            t = self.hover_thrust
        cmd: RatesCommand | TorqueCommand
        cmd = TorqueCommand(0.0, 0.0, 0.0, t) if self._torque else RatesCommand(0.0, 0.0, 0.0, t)
        return ControlOutput(cmd, None, False, why)

    def _bad_input(
        self,
        state: S,
        vehicle: VehicleState,
        ref: Reference,
        inj: Injection,
        dt: float,
        hold: HoldPoint,
    ) -> ControlOutput:
        """:meth:`_fault` naming the non-finite inputs (``vehicle.q_rad_s``, ``dt=-0.1``)."""
        bad = []
        for name, obj in (("vehicle", vehicle), ("ref", ref), ("inj", inj), ("hold", hold)):
            bad += [
                f"{name}.{f.name}" for f in fields(obj) if not math.isfinite(getattr(obj, f.name))
            ]
        if not math.isfinite(dt) or dt < 0.0:
            bad.append(f"dt={dt!r}")
        return self._fault(state, "non-finite input: " + ", ".join(bad or ["overflow"]))
