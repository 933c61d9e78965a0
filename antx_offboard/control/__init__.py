"""NDI controller of the ANT-X thesis (section 4, eqs. 3-8, Table 5). Pure: no I/O, no clock.

``Controller(config, model, hover_thrust).step(state, vehicle, ref, inj, dt, hold, excite)
-> (state, ControlOutput)``; the state is explicit (:class:`ControllerState`) so a tick can be
replayed. Output stages ``rates`` (body rates + thrust) and ``torque`` (normalized torques +
thrust).
"""

from .kinematics import (
    body_rates_to_euler_rates,
    euler_accel_to_body,
    euler_rates_to_body,
    invert_rates_dynamics,
    invert_thrust,
)
from .baseline import BaselineController, BaselineState
from .ndi import CONSERVATIVE_POLE_RAD_S, DT_MAX_S, DT_MIN_S, Controller
from .rates_design import RateAxisDesign, design_axis
from .types import (
    ControllerState,
    ControllerStatus,
    ControlOutput,
    HoldPoint,
    HoldRef,
    Injection,
    RatesCommand,
    Reference,
    TorqueCommand,
)

__all__ = [
    "CONSERVATIVE_POLE_RAD_S",
    "BaselineController",
    "BaselineState",
    "RateAxisDesign",
    "design_axis",
    "DT_MAX_S",
    "DT_MIN_S",
    "ControlOutput",
    "Controller",
    "ControllerState",
    "ControllerStatus",
    "HoldPoint",
    "HoldRef",
    "Injection",
    "RatesCommand",
    "Reference",
    "TorqueCommand",
    "body_rates_to_euler_rates",
    "euler_accel_to_body",
    "euler_rates_to_body",
    "invert_rates_dynamics",
    "invert_thrust",
]
