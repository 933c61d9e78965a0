"""NDI controller of the ANT-X thesis (section 4, eqs. 3-8, Table 5). Pure: no I/O, no clock.

``Controller(config, model, hover_thrust).step(state, vehicle, ref, inj, dt, hold, excite)
-> (state, ControlOutput)``; the state is explicit (:class:`ControllerState`) so a tick can be
replayed. Output stages ``rates`` (body rates + thrust) and ``torque`` (normalized torques +
thrust). The tick is the named pure stage functions of :mod:`.stages` in order (kinematics,
velocity commands, outer-loop tilt, vertical thrust, attitude filters, rates or torque stage);
:mod:`.baseline` is the PX4-like cascade with the same interface.
"""

from .baseline import BaselineController, BaselineState
from .ndi import CONSERVATIVE_POLE_RAD_S, DT_MAX_S, DT_MIN_S, Controller
from .rates_design import RateAxisDesign, design_axis
from .stages import (
    body_rates_to_euler_rates,
    euler_accel_to_body,
    euler_rates_to_body,
    invert_rates_dynamics,
    invert_thrust,
)
from .types import (
    ControllerState,
    ControllerStatus,
    ControlOutput,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
    TorqueCommand,
)

__all__ = [
    "CONSERVATIVE_POLE_RAD_S",
    "DT_MAX_S",
    "DT_MIN_S",
    "BaselineController",
    "BaselineState",
    "ControlOutput",
    "Controller",
    "ControllerState",
    "ControllerStatus",
    "HoldPoint",
    "Injection",
    "RateAxisDesign",
    "RatesCommand",
    "Reference",
    "TorqueCommand",
    "body_rates_to_euler_rates",
    "design_axis",
    "euler_accel_to_body",
    "euler_rates_to_body",
    "invert_rates_dynamics",
    "invert_thrust",
]
