"""Coverage-guided fuzzing of the link's input with atheris (libFuzzer): ``pip install .[fuzz]``.

    python -m bench.fuzz_link [-runs=N] [-max_total_time=S] [corpus_dir ...]

Every input is fed, as one datagram and as stream bytes, to a daemon codec
(``link.codec.Codec.decode``) and to the emulator's inbound parse
(``emulator.core.EmulatorCore.receive`` on the offboard link), with the invariants of
tests/test_input_hardening.py: nothing raises; every message passed on has finite, in-bound
state fields; the codec's counters account for every frame (``received == accepted +
unknown_id + other_sysid + duplicate + out_of_order + bad_value + time_backwards``); the
emulator's ``rx_bad == rx_bad_crc + rx_bad_data`` and its vehicle state stays finite. The first
byte of an input picks how the rest is read: raw bytes, CRC-valid frames built from fuzzed
fields (senders, sequence numbers, times, NaN/Inf/huge values: the screening past the CRC), or
edits of a valid ATTITUDE / LOCAL_POSITION_NED / COMMAND_ACK / HEARTBEAT frame. A violated invariant raises,
and libFuzzer writes the input to ``crash-*``. libFuzzer prints ``#N DONE`` at the end
(``stat::number_of_executed_units`` with ``-print_final_stats=1``).
"""

from __future__ import annotations

import math
import sys

import atheris
from pymavlink.dialects.v20 import common as mavlink  # imported first: not instrumented

with atheris.instrument_imports(include=["antx_offboard.link", "antx_offboard.emulator"]):
    from antx_offboard.emulator import EmulatorConfig, build_core
    from antx_offboard.link import messages as M
    from antx_offboard.link.codec import Codec

_REASONS = ("accepted", "unknown_id", "other_sysid", "duplicate", "out_of_order", "bad_value",
            "time_backwards")


def _seeds() -> list[bytes]:
    mav = mavlink.MAVLink(None, 1, 1)
    out = []
    for i, m in enumerate((mavlink.MAVLink_attitude_message(1000, 0.1, -0.2, 0.3, 0.4, 0.5, 0.6),
                           mavlink.MAVLink_local_position_ned_message(1000, 1, 2, -3, 0.1, 0.2, 0.3),
                           mavlink.MAVLink_command_ack_message(176, 0, 0, 0, 1, 191),
                           mavlink.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3))):
        mav.seq = i
        out.append(m.pack(mav))
    return out


_SEEDS = _seeds()
_CORE = build_core(EmulatorConfig(seed=1), ("127.0.0.1", 9), ("127.0.0.1", 9))
_CORE.start()


def _check_messages(msgs: list[M.Message]) -> None:
    for m in msgs:
        if M.out_of_bounds(m) is not None:
            raise AssertionError(f"out-of-bound message passed on: {m!r}")
        for name in getattr(type(m), "__slots__", ()):
            v = getattr(m, name)
            if isinstance(v, float) and name not in ("value", "wire_value") and not math.isfinite(v):
                raise AssertionError(f"non-finite {name} passed on: {m!r}")


def _check_codec(c: Codec) -> None:
    s = c.stats
    if s.received != sum(getattr(s, r) for r in _REASONS):
        raise AssertionError(f"counters do not account for every frame: {s}")


def _structured(fdp: atheris.FuzzedDataProvider) -> bytes:
    """1-6 CRC-valid frames with fuzzed senders, sequence numbers, times and field values (NaN,
    Inf, huge), with garbage between: reaches the screening past the CRC check."""
    out = b""
    for _ in range(fdp.ConsumeIntInRange(1, 6)):
        mav = mavlink.MAVLink(None, fdp.ConsumeIntInRange(0, 255), fdp.ConsumeIntInRange(0, 255))
        mav.seq = fdp.ConsumeIntInRange(0, 255)
        kind = fdp.ConsumeIntInRange(0, 5)
        t = fdp.ConsumeIntInRange(0, 2**32 - 1)
        f = [fdp.ConsumeFloat() for _ in range(6)]
        if kind == 0:
            msg = mavlink.MAVLink_attitude_message(t, *f)
        elif kind == 1:
            msg = mavlink.MAVLink_local_position_ned_message(t, *f)
        elif kind == 2:
            msg = mavlink.MAVLink_actuator_output_status_message(
                t, fdp.ConsumeIntInRange(0, 255), [fdp.ConsumeFloat() for _ in range(32)])
        elif kind == 3:
            msg = mavlink.MAVLink_set_attitude_target_message(
                t, 1, fdp.ConsumeIntInRange(0, 255), fdp.ConsumeIntInRange(0, 255), f[:4], *f[4:],
                fdp.ConsumeFloat(), fdp.ConsumeFloat())
        elif kind == 4:
            msg = mavlink.MAVLink_command_long_message(
                1, fdp.ConsumeIntInRange(0, 1), fdp.ConsumeIntInRange(0, 600), 0, *f,
                fdp.ConsumeFloat())
        else:
            msg = mavlink.MAVLink_statustext_message(
                fdp.ConsumeIntInRange(0, 7), fdp.ConsumeBytes(50), fdp.ConsumeIntInRange(0, 3),
                fdp.ConsumeIntInRange(0, 3))
        try:
            out += msg.pack(mav)
        except Exception:  # noqa: BLE001, S112 - a value the packer refuses: not an input
            continue
        out += fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 3))
    return out


def _input(data: bytes) -> bytes:
    """Mode byte 0-63: the bytes as they are; 64-127: CRC-valid frames of fuzzed fields;
    else a seed frame with the rest as edits."""
    if not data or data[0] < 64:
        return data[1:]
    if data[0] < 128:
        return _structured(atheris.FuzzedDataProvider(data[1:]))
    fdp = atheris.FuzzedDataProvider(data[1:])
    frame = bytearray(_SEEDS[fdp.ConsumeIntInRange(0, len(_SEEDS) - 1)])
    for _ in range(fdp.ConsumeIntInRange(0, 4)):
        op = fdp.ConsumeIntInRange(0, 3)
        i = fdp.ConsumeIntInRange(0, len(frame) - 1) if frame else 0
        if op == 0 and frame:
            frame[i] ^= 1 << fdp.ConsumeIntInRange(0, 7)
        elif op == 1:
            del frame[i:]
        elif op == 2:
            frame[i:i] = fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 32))
        else:
            frame += bytes(frame)
    return bytes(frame) + fdp.ConsumeBytes(fdp.remaining_bytes())


def test_one_input(data: bytes) -> None:
    buf = _input(data)
    c = Codec()
    _check_messages(c.decode(buf, 0, datagram=True))
    _check_codec(c)
    s = Codec()
    _check_messages(s.decode(buf, 0))
    _check_codec(s)
    _CORE.receive("offboard", buf, ("127.0.0.1", 9))
    _CORE.step()
    _CORE.drain()
    st = _CORE.links["offboard"].stats
    if st.rx_bad != st.rx_bad_crc + st.rx_bad_data:
        raise AssertionError(f"emulator rx_bad {st.rx_bad} != crc {st.rx_bad_crc} + data {st.rx_bad_data}")
    v = _CORE.vehicle.truth
    if not all(math.isfinite(x) for x in (v.x_m, v.y_m, v.z_m, v.roll_rad, v.pitch_rad, v.yaw_rad)):
        raise AssertionError("emulator vehicle state went non-finite")


def main(argv: list[str] | None = None) -> None:
    atheris.Setup(list(sys.argv if argv is None else argv), test_one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
