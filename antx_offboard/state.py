"""Typed vehicle state shared by the core (controller, safety, experiments) and the shell.

SI units, NED world frame, FRD body frame, ZYX Euler angles (roll phi, pitch theta, yaw psi).
Pure data: the link decodes MAVLink into this; the sim produces it directly.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from typing import Any, TypeVar

# The rotation maths lives in ``geometry``; its names are re-exported here only for the
# importers not yet moved to ``antx_offboard.geometry`` (control/). New code imports geometry.
from .geometry import body_to_ned, euler_to_dcm, euler_to_quat, ned_to_body, quat_to_euler, wrap_pi

__all__ = ["VehicleState", "body_to_ned", "euler_to_dcm", "euler_to_quat", "fast_init", "fast_new", "ned_to_body",
           "quat_to_euler", "wrap_pi"]

T = TypeVar("T")


def fast_init(cls: type[T]) -> type[T]:
    """Give a frozen slots dataclass an ``__init__`` that stores each field through its slot
    descriptor: the same signature, defaults and immutability, at about half the cost of the
    generated one (which calls ``object.__setattr__`` per field). For the records the control
    tick builds (vehicle state, controller state, decisions); written here, in the core every
    layer may import, because dataclasses offers no such option. Apply it above ``@dataclass``."""
    env: dict[str, Any] = {}
    params = []
    kw_params = []      # keyword-only fields (kw_only=True): after a bare *, as dataclass does
    body = []
    for f in fields(cls):  # type: ignore[arg-type]
        if f.default_factory is not MISSING:  # type: ignore[misc]
            raise TypeError(f"fast_init: {cls.__name__}.{f.name} has a default_factory")
        if not f.init:
            raise TypeError(f"fast_init: {cls.__name__}.{f.name} is not an __init__ field")
        env[f"_set_{f.name}"] = getattr(cls, f.name).__set__
        if f.default is not MISSING:
            env[f"_default_{f.name}"] = f.default
            param = f"{f.name}=_default_{f.name}"
        else:
            param = f.name
        (kw_params if f.kw_only else params).append(param)
        body.append(f"    _set_{f.name}(self, {f.name})\n")
    sig = ", ".join(["self", *params, *(["*", *kw_params] if kw_params else [])])
    exec(f"def __init__({sig}):\n{''.join(body)}", env)  # noqa: S102
    init = env["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[misc]
    return cls


def fast_new(cls: type[T]) -> Any:
    """A positional constructor ``new(field0, field1, ...)`` (every field, in order, no
    defaults) of a frozen slots dataclass, for records built every control tick: about a
    third of the cost of :func:`fast_init`'s ``__init__`` for ControllerState's 24 fields.

    It fills an instance of a plain twin class with the same ``__slots__`` (a slot store,
    no descriptor call per field) and then gives it ``cls`` as its class (``__class__``
    assignment, allowed between classes of identical layout). The result is an ordinary
    ``cls`` instance: same fields, equality, hash, immutability; ``cls.__init__`` (and so
    ``__post_init__``) is not run, so only for dataclasses without one. Hand-written here for
    the same reason as :func:`fast_init`: dataclasses has no cheaper way to build a frozen
    record."""
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    slots = getattr(cls, "__slots__", None)
    if (not getattr(cls, "__dataclass_params__", None) or not cls.__dataclass_params__.frozen  # type: ignore[attr-defined]
            or slots is None or tuple(slots) != tuple(names) or cls.__bases__ != (object,)):
        raise TypeError(f"fast_new: {cls.__name__} is not a frozen slots dataclass of its own fields")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"fast_new: {cls.__name__} has a __post_init__")
    twin = type(f"_{cls.__name__}Twin", (), {"__slots__": tuple(names)})
    env: dict[str, Any] = {"_twin": twin, "_cls": cls}
    body = "".join(f"    o.{n} = {n}\n" for n in names)
    exec(f"def new({', '.join(names)}):\n    o = _twin()\n{body}    o.__class__ = _cls\n    return o\n",  # noqa: S102
         env)
    new = env["new"]
    new.__qualname__ = f"fast_new.<{cls.__qualname__}>"
    new.__doc__ = f"A {cls.__name__} of every field, positionally (state.fast_new)."
    return new


@fast_init
@dataclass(frozen=True, slots=True)
class VehicleState:
    """Kinematic state of the vehicle at vehicle time ``t_s``.

    Position and velocity are NED, relative to the vehicle's local origin; the body velocity
    (u, v, w) of the thesis models is derived from them and the attitude.
    """

    t_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0

    @property
    def body_velocity(self) -> tuple[float, float, float]:
        """(u, v, w) [m/s] in the FRD body frame."""
        return ned_to_body(self.roll_rad, self.pitch_rad, self.yaw_rad, self.vx_m_s, self.vy_m_s, self.vz_m_s)

    @property
    def tilt_rad(self) -> float:
        """Angle between body z and NED down [rad]."""
        c = math.cos(self.roll_rad) * math.cos(self.pitch_rad)
        return math.acos(max(-1.0, min(1.0, c)))

    def is_finite(self) -> bool:
        return all(math.isfinite(getattr(self, f)) for f in self.__slots__)  # type: ignore[attr-defined]
