"""Connection strings (MAVSDK and pymavlink styles) and PX4 mode numbers."""

from __future__ import annotations

import pytest

from antx_offboard.errors import LinkError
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
