"""Connection strings -> :class:`Endpoint`.

Both styles that flight-test people type are accepted (DESIGN.md, "MAVLink conventions"):

=================================  ===========================================================
MAVSDK style                       pymavlink (mavutil) style
=================================  ===========================================================
``udpin://0.0.0.0:14540``          ``udpin:0.0.0.0:14540``  (bind, answer the last sender)
``udp://:14540`` (= udpin)         ``udp:0.0.0.0:14540``    (= udpin, as in both libraries)
``udpout://127.0.0.1:14580``       ``udpout:127.0.0.1:14580`` (send to a fixed peer)
``tcp://127.0.0.1:5760``           ``tcp:127.0.0.1:5760``   (TCP client; ``tcpout`` too)
``serial:///dev/ttyACM0:921600``   ``/dev/ttyUSB0,921600`` or ``/dev/ttyUSB0:921600``
=================================  ===========================================================

Hosts may be IPv4, a name, or a bracketed IPv6 address (``udpin://[::]:14540``). A serial port
without a baud rate gets :data:`DEFAULT_BAUD_MAVSDK` (57600) in MAVSDK style and
:data:`DEFAULT_BAUD_PYMAVLINK` (115200, mavutil's default) in pymavlink style.

Anything else raises :class:`antx_offboard.errors.LinkError` with one line that names the
string and what is wrong.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass

from ..errors import LinkError

__all__ = [
    "DEFAULT_BAUD_MAVSDK",
    "DEFAULT_BAUD_PYMAVLINK",
    "Endpoint",
    "EndpointKind",
    "parse_endpoint",
]

DEFAULT_BAUD_MAVSDK = 57600
DEFAULT_BAUD_PYMAVLINK = 115200

_SCHEMES_HELP = (
    "expected udpin://host:port, udpout://host:port, udp://host:port, tcp://host:port, "
    "serial:///dev/tty...:baud, or pymavlink udpin:/udpout:/udp:/tcp:host:port or "
    "/dev/tty...[,baud]"
)


class EndpointKind(enum.StrEnum):
    """How the link talks to the vehicle."""

    UDPIN = "udpin"
    """Bind ``host:port``; reply to whoever sent to us last (mavutil ``udpin``)."""
    UDPOUT = "udpout"
    """Send to ``host:port`` from an ephemeral local port; accept replies."""
    TCP = "tcp"
    """TCP client to ``host:port``."""
    SERIAL = "serial"
    """A tty ``device`` at ``baud``."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed connection string. ``host``/``port`` for UDP/TCP, ``device``/``baud`` for serial."""

    kind: EndpointKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind is EndpointKind.SERIAL:
            return f"serial://{self.device}:{self.baud}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.kind.value}://{host}:{self.port}"


_ALIASES = {
    "udpin": EndpointKind.UDPIN,
    "udp": EndpointKind.UDPIN,
    "udpout": EndpointKind.UDPOUT,
    "tcp": EndpointKind.TCP,
    "tcpout": EndpointKind.TCP,
    "serial": EndpointKind.SERIAL,
}
_UNSUPPORTED = {
    "tcpin": "TCP server (tcpin) is not supported; use tcp://host:port to connect to a server",
    "udpbcast": "UDP broadcast (udpbcast) is not supported; use udpin or udpout",
    "serial_flowcontrol": "serial with flow control is not supported; use serial://",
    "mcast": "multicast is not supported; use udpin or udpout",
}
_SCHEME_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_+.-]*)(://|:)(.*)$")


def _fail(text: str, problem: str) -> LinkError:
    return LinkError(f"bad connection string {text!r}: {problem}")


def _parse_port(text: str, port: str, *, allow_zero: bool) -> int:
    if port == "":
        raise _fail(text, "missing port (e.g. :14540)")
    if not port.isdigit():
        raise _fail(text, f"bad port {port!r} (not a number)")
    value = int(port)
    low = 0 if allow_zero else 1
    if not low <= value <= 65535:
        raise _fail(text, f"bad port {value} (must be {low}..65535)")
    return value


def _split_host_port(text: str, rest: str) -> tuple[str, str]:
    """``host:port`` or ``[v6]:port`` -> (host, port-string). A bare host gives port ''."""
    if rest.startswith("["):
        close = rest.find("]")
        if close < 0:
            raise _fail(text, "unterminated '[' in IPv6 host")
        host, after = rest[1:close], rest[close + 1 :]
        if after and not after.startswith(":"):
            raise _fail(text, f"unexpected {after!r} after IPv6 host")
        return host, after[1:]
    if rest.count(":") > 1:
        raise _fail(text, "IPv6 hosts must be bracketed, e.g. udpin://[::]:14540")
    host, sep, port = rest.partition(":")
    return host, port if sep else ""


def _network(text: str, kind: EndpointKind, rest: str) -> Endpoint:
    if "/" in rest.rstrip("/"):
        raise _fail(text, f"unexpected path in {rest!r} (expected host:port)")
    host, port = _split_host_port(text, rest.rstrip("/"))
    if kind is EndpointKind.UDPIN:
        host = host or "0.0.0.0"
        # Port 0 = let the OS pick (tests, ephemeral listeners); read it back from the transport.
        return Endpoint(kind, host=host, port=_parse_port(text, port, allow_zero=True))
    if not host:
        raise _fail(text, f"missing host for {kind.value} (e.g. {kind.value}://127.0.0.1:14580)")
    return Endpoint(kind, host=host, port=_parse_port(text, port, allow_zero=False))


def _serial(text: str, rest: str, default_baud: int) -> Endpoint:
    """``/dev/ttyX``, ``/dev/ttyX:BAUD`` or ``/dev/ttyX,BAUD``."""
    device, baud_text = rest, ""
    head, found, tail = rest.rpartition(",")
    if found:
        device, baud_text = head, tail
    else:
        # ':' also appears inside /dev/serial/by-path names; only a numeric tail is a baud rate.
        head, found, tail = rest.rpartition(":")
        if found and "/" not in tail and (tail.isdigit() or tail == ""):
            device, baud_text = head, tail
            if tail == "":
                raise _fail(text, "missing baud rate after ':'")
        else:
            found = ""
    if not device:
        raise _fail(text, "missing serial device (e.g. /dev/ttyACM0)")
    if not device.startswith("/"):
        raise _fail(text, f"serial device {device!r} must be an absolute path like /dev/ttyACM0")
    if not found:
        baud = default_baud
    elif not baud_text.isdigit() or int(baud_text) <= 0:
        raise _fail(text, f"bad baud rate {baud_text!r} (e.g. 57600, 921600)")
    else:
        baud = int(baud_text)
    return Endpoint(EndpointKind.SERIAL, device=device, baud=baud)


def parse_endpoint(text: str | Endpoint) -> Endpoint:
    """Parse a MAVSDK- or pymavlink-style connection string (see the module docstring).

    An :class:`Endpoint` is returned unchanged. Raises :class:`LinkError` on anything else.
    """
    if isinstance(text, Endpoint):
        return text
    if not isinstance(text, str):
        raise LinkError(f"bad connection string {text!r}: not a string")
    s = text.strip()
    if not s:
        raise _fail(text, f"empty; {_SCHEMES_HELP}")
    if s.startswith("/"):
        # pymavlink serial: the device path itself.
        return _serial(text, s, DEFAULT_BAUD_PYMAVLINK)
    m = _SCHEME_RE.match(s)
    if m is None:
        raise _fail(text, f"no scheme; {_SCHEMES_HELP}")
    scheme, sep, rest = m.group(1).lower(), m.group(2), m.group(3)
    mavsdk_style = sep == "://"
    if scheme in _UNSUPPORTED:
        raise _fail(text, _UNSUPPORTED[scheme])
    kind = _ALIASES.get(scheme)
    if kind is None:
        raise _fail(text, f"unknown scheme {scheme!r}; {_SCHEMES_HELP}")
    if kind is EndpointKind.SERIAL:
        return _serial(text, rest, DEFAULT_BAUD_MAVSDK if mavsdk_style else DEFAULT_BAUD_PYMAVLINK)
    if not rest:
        raise _fail(text, "missing host:port")
    return _network(text, kind, rest)
