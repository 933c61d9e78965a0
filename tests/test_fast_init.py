"""state.fast_init: the generated __init__ of a frozen slots dataclass, cheaper, same contract."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from antx_offboard.link import messages as M
from antx_offboard.state import VehicleState, fast_init


@dataclasses.dataclass(frozen=True, slots=True)
class _Plain:
    a: float
    b: int = 2


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class _Kw:
    a: float = 1.0
    b: str = "x"


@dataclasses.dataclass(frozen=True, slots=True)
class _Mixed:
    a: float
    b: int = dataclasses.field(default=3, kw_only=True)
    c: float = 4.0


@pytest.mark.parametrize("cls", [_Plain, _Kw, _Mixed])
def test_same_signature_values_and_immutability_as_the_dataclass_init(cls) -> None:
    before = inspect.signature(cls.__init__)
    args = {"a": 0.5} if cls is not _Kw else {"b": "y"}
    ref = cls(**args)
    fast = fast_init(cls)
    assert [(p.name, p.kind, p.default) for p in inspect.signature(fast.__init__).parameters.values()] \
        == [(p.name, p.kind, p.default) for p in before.parameters.values()]
    obj = cls(**args)
    assert obj == ref and dataclasses.asdict(obj) == dataclasses.asdict(ref)
    with pytest.raises(dataclasses.FrozenInstanceError):
        obj.a = 2.0  # type: ignore[misc]


def test_keyword_only_messages_refuse_positional_arguments() -> None:
    with pytest.raises(TypeError):
        M.Attitude(1.0)  # type: ignore[misc]
    a = M.Attitude(time_boot_s=2.0, roll_rad=0.1, sysid=3, raw=b"\xfd")
    assert (a.time_boot_s, a.roll_rad, a.sysid, a.compid, a.raw) == (2.0, 0.1, 3, 0, b"\xfd")
    assert dataclasses.replace(a, roll_rad=0.2).roll_rad == 0.2


def test_a_default_factory_is_refused() -> None:
    @dataclasses.dataclass(frozen=True, slots=True)
    class WithFactory:
        xs: list = dataclasses.field(default_factory=list)

    with pytest.raises(TypeError, match="default_factory"):
        fast_init(WithFactory)


def test_vehicle_state_keeps_its_positional_signature() -> None:
    vs = VehicleState(1.0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0)
    assert vs.t_s == 1.0 and vs.z_m == -3.0
