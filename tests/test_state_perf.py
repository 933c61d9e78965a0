"""state.fast_new: the positional constructor of a frozen slots dataclass for the control tick."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from antx_offboard.control.types import ControllerState, ControlOutput, RatesCommand
from antx_offboard.state import fast_new


def test_the_record_is_the_dataclass_one() -> None:
    args = tuple(0.5 * k for k in range(23)) + (7,)
    new = fast_new(ControllerState)
    a, b = new(*args), ControllerState(*args)
    assert type(a) is ControllerState
    assert a == b and hash(a) == hash(b) and repr(a) == repr(b)
    assert dataclasses.astuple(a) == args
    assert pickle.loads(pickle.dumps(a)) == b
    assert dataclasses.replace(a, ticks=8) == dataclasses.replace(b, ticks=8)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.ticks = 9  # type: ignore[misc]
    assert not hasattr(a, "__dict__")


def test_every_field_is_required_positionally() -> None:
    new = fast_new(ControlOutput)
    cmd = RatesCommand(0.1, 0.2, 0.3, 0.4)
    assert new(cmd, None, False, "why") == ControlOutput(cmd, None, False, "why")
    with pytest.raises(TypeError):
        new(cmd, None)  # no defaults


@dataclasses.dataclass(slots=True)
class _Mutable:
    a: float


@dataclasses.dataclass(frozen=True)
class _NoSlots:
    a: float


@dataclasses.dataclass(frozen=True, slots=True)
class _PostInit:
    a: float

    def __post_init__(self) -> None:
        pass


@pytest.mark.parametrize("cls", [_Mutable, _NoSlots, _PostInit])
def test_refuses_what_it_cannot_build_faithfully(cls) -> None:
    with pytest.raises(TypeError):
        fast_new(cls)
