"""Connection strings (MAVSDK and pymavlink styles) and PX4 mode numbers."""

from __future__ import annotations

import pytest

from antx_offboard.errors import LinkError
from antx_offboard.link import px4_mode
from antx_offboard.link.connection import Endpoint, EndpointKind, parse_endpoint

UDPIN, UDPOUT, TCP, SERIAL = (EndpointKind.UDPIN, EndpointKind.UDPOUT, EndpointKind.TCP,
                              EndpointKind.SERIAL)


@pytest.mark.parametrize(
    "text, expected",
    [
        # MAVSDK style
        ("udpin://0.0.0.0:14540", Endpoint(UDPIN, host="0.0.0.0", port=14540)),
        ("udp://:14540", Endpoint(UDPIN, host="0.0.0.0", port=14540)),  # MAVSDK: udp = listen
        ("udp://127.0.0.1:14550", Endpoint(UDPIN, host="127.0.0.1", port=14550)),
        ("udpout://127.0.0.1:14580", Endpoint(UDPOUT, host="127.0.0.1", port=14580)),
        ("tcp://192.168.1.5:5760", Endpoint(TCP, host="192.168.1.5", port=5760)),
        ("tcpout://localhost:5760", Endpoint(TCP, host="localhost", port=5760)),
        ("serial:///dev/ttyACM0:921600", Endpoint(SERIAL, device="/dev/ttyACM0", baud=921600)),
        ("serial:///dev/ttyACM0", Endpoint(SERIAL, device="/dev/ttyACM0", baud=57600)),
        ("udpin://[::]:14540", Endpoint(UDPIN, host="::", port=14540)),
        ("UDPIN://0.0.0.0:14540", Endpoint(UDPIN, host="0.0.0.0", port=14540)),
        ("  udpin://0.0.0.0:14540  ", Endpoint(UDPIN, host="0.0.0.0", port=14540)),
        ("udpin://0.0.0.0:0", Endpoint(UDPIN, host="0.0.0.0", port=0)),  # OS picks the port
        # pymavlink (mavutil) style
        ("udpin:0.0.0.0:14540", Endpoint(UDPIN, host="0.0.0.0", port=14540)),
        ("udp:0.0.0.0:14550", Endpoint(UDPIN, host="0.0.0.0", port=14550)),
        ("udpout:127.0.0.1:14580", Endpoint(UDPOUT, host="127.0.0.1", port=14580)),
        ("tcp:127.0.0.1:5760", Endpoint(TCP, host="127.0.0.1", port=5760)),
        ("/dev/ttyUSB0", Endpoint(SERIAL, device="/dev/ttyUSB0", baud=115200)),
        ("/dev/ttyUSB0,921600", Endpoint(SERIAL, device="/dev/ttyUSB0", baud=921600)),
        ("/dev/ttyUSB0:921600", Endpoint(SERIAL, device="/dev/ttyUSB0", baud=921600)),
        ("serial:/dev/ttyUSB0:57600", Endpoint(SERIAL, device="/dev/ttyUSB0", baud=57600)),
        # ':' inside a by-path device name is part of the name, not a baud rate
        ("/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0",
         Endpoint(SERIAL, device="/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0", baud=115200)),
    ],
)
def test_parses_both_styles(text: str, expected: Endpoint) -> None:
    assert parse_endpoint(text) == expected


def test_endpoint_passes_through_and_round_trips_through_str() -> None:
    ep = parse_endpoint("udpout:127.0.0.1:14580")
    assert parse_endpoint(ep) is ep
    assert str(ep) == "udpout://127.0.0.1:14580"
    for text in ("udpin://[::1]:14540", "serial:///dev/ttyACM0:921600", "tcp://h:1"):
        assert parse_endpoint(str(parse_endpoint(text))) == parse_endpoint(text)


@pytest.mark.parametrize(
    "text, problem",
    [
        ("", "empty"),
        ("foo://x:1", "unknown scheme 'foo'"),
        ("http://localhost:80", "unknown scheme 'http'"),
        ("127.0.0.1:14540", "no scheme"),
        ("udpin://0.0.0.0", "missing port"),
        ("udpin:0.0.0.0", "missing port"),
        ("udpin://0.0.0.0:", "missing port"),
        ("udpin://0.0.0.0:abc", "bad port 'abc'"),
        ("udpin://0.0.0.0:70000", "bad port 70000"),
        ("udpout://127.0.0.1:0", "bad port 0"),
        ("udpout://:14580", "missing host"),
        ("tcp://:5760", "missing host"),
        ("udpin://", "missing host:port"),
        ("udpin://::1:14540", "IPv6 hosts must be bracketed"),
        ("udpin://[::1:14540", "unterminated"),
        ("udpin://0.0.0.0:14540/extra", "unexpected path"),
        ("tcpin:0.0.0.0:5760", "not supported"),
        ("udpbcast:255.255.255.255:14550", "not supported"),
        ("serial://ttyUSB0", "absolute path"),
        ("serial://", "missing serial device"),
        ("/dev/ttyUSB0,fast", "bad baud rate 'fast'"),
        ("/dev/ttyUSB0,", "bad baud rate ''"),
        ("/dev/ttyUSB0,0", "bad baud rate '0'"),
        ("/dev/ttyUSB0:", "missing baud rate"),
    ],
)
def test_bad_strings_raise_one_line_link_error(text: str, problem: str) -> None:
    with pytest.raises(LinkError) as info:
        parse_endpoint(text)
    msg = str(info.value)
    assert "\n" not in msg
    assert repr(text) in msg  # names the string
    assert problem in msg  # and what is wrong


def test_not_a_string_is_a_link_error() -> None:
    with pytest.raises(LinkError, match="not a string"):
        parse_endpoint(14540)  # type: ignore[arg-type]


# --- PX4 modes (px4_custom_mode.h: main << 16 | sub << 24) --------------------------------------

def test_custom_mode_numbers_hand_checked() -> None:
    assert px4_mode.OFFBOARD == 6 * 65536 == 393216
    assert px4_mode.AUTO_LOITER == 4 * 65536 + 3 * 16777216 == 50593792
    assert px4_mode.AUTO_LAND == 4 * 65536 + 6 * 16777216 == 100925440
    assert px4_mode.POSCTL == 3 * 65536 == 196608
    assert px4_mode.AUTO_TAKEOFF == 4 * 65536 + 2 * 16777216 == 33816576
    assert px4_mode.custom_mode(px4_mode.MainMode.STABILIZED) == 458752


def test_mode_names_both_ways() -> None:
    assert px4_mode.mode_name(50593792) == "AUTO.LOITER"
    assert px4_mode.mode_name(393216) == "OFFBOARD"
    assert px4_mode.mode_name(px4_mode.MANUAL) == "MANUAL"
    assert px4_mode.mode_name(px4_mode.custom_mode(3, 1)) == "POSCTL.1"
    assert px4_mode.mode_name(px4_mode.custom_mode(4, 99)) == "AUTO.99"
    assert px4_mode.mode_name(px4_mode.custom_mode(42)) == "UNKNOWN(42.0)"
    for name in ("MANUAL", "ALTCTL", "POSCTL", "ACRO", "OFFBOARD", "STABILIZED", "AUTO.READY",
                 "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.RTL", "AUTO.LAND"):
        assert px4_mode.mode_name(px4_mode.parse_mode(name)) == name
    assert px4_mode.parse_mode("auto.loiter") == px4_mode.parse_mode("HOLD") == 50593792
    assert px4_mode.split_custom_mode(50593792) == (4, 3)


@pytest.mark.parametrize("bad", ["FLY", "AUTO", "AUTO.NOPE", "OFFBOARD.X"])
def test_parse_mode_rejects_unknown(bad: str) -> None:
    with pytest.raises(ValueError):
        px4_mode.parse_mode(bad)


def test_do_set_mode_params_are_unpacked_main_and_sub() -> None:
    # PX4 commander: base_mode = param1, custom_main_mode = (uint8_t)param2, sub = (uint8_t)param3
    assert px4_mode.do_set_mode_params(px4_mode.OFFBOARD) == (1.0, 6.0, 0.0)
    assert px4_mode.do_set_mode_params(px4_mode.AUTO_LOITER) == (1.0, 4.0, 3.0)
