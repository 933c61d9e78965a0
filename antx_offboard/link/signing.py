"""MAVLink 2 message signing: the key file, the signing configuration, and the receive gate.

The signing itself is pymavlink's (``MAVLink.signing``: ``secret_key``, ``link_id``,
``timestamp``, ``sign_outgoing``, ``allow_unsigned_callback``): its ``pack`` appends the 13-byte
signature (link id, 48-bit timestamp, first 6 bytes of SHA-256(key + header + payload + CRC +
link id + timestamp)) and increments the timestamp, and its parser verifies signatures and
rejects a timestamp that is not newer than the last one of its (link id, sysid, compid) stream,
or a new stream more than one minute behind our own timestamp. See
https://mavlink.io/en/guide/message_signing.html.

Written here, because pymavlink lacks it:

- :func:`load_key`: the key file (64 hex characters on one line, mode ``0600`` or stricter).
- :func:`signing_timestamp`: the spec's time stamp (10 us units since 2015-01-01 00:00:00 UTC).
- :class:`SignatureGate`: installed on a pymavlink parser, it tells the three kinds of
  rejection apart (``unsigned``, ``bad_signature``, ``replayed``; pymavlink returns one False
  for all) and counts them, and it lets only authentic frames move a stream's time stamp
  (pymavlink stores the time stamp of a frame *before* it compares the signature, so one forged
  frame with a far-future time stamp would lock the genuine sender out). A signed frame that
  fails verification is never taken as an unsigned one (pymavlink would ask the unsigned
  callback for it too).
- :meth:`SignatureGate.advance`: the timestamp follows the clock (pymavlink only adds one per
  frame), so a peer that restarts later still finds us within its one-minute window.
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError

__all__ = [
    "KEY_BYTES",
    "SIGNING_EPOCH_UNIX_S",
    "SignatureGate",
    "SigningConfig",
    "load_key",
    "load_signing",
    "signing_timestamp",
    "timestamp_now",
]

#: Secret key length [bytes] (64 hexadecimal characters in the file).
KEY_BYTES = 32
#: 2015-01-01 00:00:00 UTC as a Unix time [s]: the origin of MAVLink signing time stamps.
SIGNING_EPOCH_UNIX_S = 1_420_070_400
_TS_MAX = (1 << 48) - 1
_NEW_STREAM_WINDOW = 6_000_000          # pymavlink/C: a new stream may be 1 min behind [10 us]
_REJECTION = "Invalid signature"        # pymavlink's MAVError text for a refused frame


def signing_timestamp(unix_ns: int) -> int:
    """A Unix time [ns] as a MAVLink signing time stamp [10 us since 2015-01-01 UTC], 48 bit."""
    ts = (int(unix_ns) - SIGNING_EPOCH_UNIX_S * 1_000_000_000) // 10_000
    return min(max(ts, 0), _TS_MAX)


def timestamp_now() -> int:
    """The signing time stamp of the wall clock now (``time.time_ns``)."""
    return signing_timestamp(time.time_ns())


@dataclass(frozen=True)
class SigningConfig:
    """What a link needs to sign and verify.

    Attributes
    ----------
    key
        The 32-byte secret key (not shown in ``repr``).
    link_id
        Our link id (0-255) in the signatures we send.
    require_signed
        Reject received frames that carry no signature (a frame with a wrong signature or a
        replayed one is always rejected).
    initial_timestamp
        First time stamp [10 us since 2015-01-01 UTC]; the link keeps it monotonic from there.
    source
        Where the key came from (the file), for messages.
    """

    key: bytes = field(repr=False)
    link_id: int = 0
    require_signed: bool = True
    initial_timestamp: int = 0
    source: str = ""

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {self.link_id}")
        if not 0 <= self.initial_timestamp <= _TS_MAX:
            raise ValueError(f"initial_timestamp must be 0..2^48-1, got {self.initial_timestamp}")


def load_key(path: str | Path) -> bytes:
    """Read a signing key file: 64 hexadecimal characters (one line; a final newline is fine).

    Refused with a one-line :class:`ConfigError` naming the file and the reason when the file
    is missing, readable or writable by group or others (``mode & 0o077``: make it
    ``chmod 600``), not 64 characters, or not hexadecimal.
    """
    p = Path(path)
    try:
        with open(p, "rb") as f:
            mode = os.fstat(f.fileno()).st_mode
            if not stat.S_ISREG(mode):
                raise ConfigError(f"{p}: signing key: not a regular file")
            if mode & 0o077:
                raise ConfigError(f"{p}: signing key: mode {stat.S_IMODE(mode):04o} lets group or "
                                  "others read or write it (chmod 600)")
            raw = f.read(1024)
    except OSError as exc:
        raise ConfigError(f"{p}: signing key: {exc.strerror or exc}") from None
    lines = raw.splitlines()
    text = lines[0].strip() if len(lines) == 1 else b""
    if len(lines) != 1:
        raise ConfigError(f"{p}: signing key: expected one line of 64 hexadecimal characters, "
                          f"got {len(lines)} lines")
    if len(text) != 2 * KEY_BYTES:
        raise ConfigError(f"{p}: signing key: expected 64 hexadecimal characters (32 bytes), "
                          f"got {len(text)}")
    try:
        return bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        raise ConfigError(f"{p}: signing key: not hexadecimal (0-9, a-f)") from None


def load_signing(path: str | Path, *, link_id: int = 0, require_signed: bool = True,
                 initial_timestamp: int | None = None) -> SigningConfig:
    """:func:`load_key` + the time stamp of now (or ``initial_timestamp``) as a SigningConfig."""
    key = load_key(path)
    ts = timestamp_now() if initial_timestamp is None else int(initial_timestamp)
    return SigningConfig(key, int(link_id), bool(require_signed), ts, str(path))


def _all_unsigned_refused(_msg_id: int) -> bool:
    return False


def _all_unsigned_accepted(_msg_id: int) -> bool:
    return True


class SignatureGate:
    """Signing on one pymavlink ``MAVLink`` object (parser and packer), with counters.

    Parameters
    ----------
    mav
        The generated dialect's ``MAVLink`` instance to sign with and verify on.
    key, link_id, timestamp
        Secret key (32 bytes), our link id, the first time stamp [10 us since 2015 UTC].
    accept_unsigned
        ``msg_id -> bool``: whether an unsigned frame of that id is taken. Default: none is.
    sign_outgoing
        Sign what ``mav`` packs.
    streams
        The (link id, sysid, compid) -> last time stamp table; pass one dict to several gates
        (PX4: one table for every link, so a frame cannot be replayed on another link).

    Frames the gate refuses come out of pymavlink's robust parser as BAD_DATA with the reason
    ``"Invalid signature"``: :meth:`refused` tells those apart (they are already counted here).
    """

    def __init__(self, mav: Any, key: bytes, link_id: int = 0, timestamp: int = 0, *,
                 accept_unsigned: Callable[[int], bool] | None = None, sign_outgoing: bool = True,
                 streams: dict[tuple[int, int, int], int] | None = None) -> None:
        self.mav = mav
        self.accept_unsigned = accept_unsigned or _all_unsigned_refused
        self.unsigned = 0            #: unsigned frames refused
        self.bad_signature = 0       #: signed frames whose signature does not verify
        self.replayed = 0            #: authentic frames with an old time stamp (replays, stale streams)
        self.unsigned_accepted = 0   #: unsigned frames taken (``accept_unsigned``)
        self._pending: str | None = None
        self._sign_outgoing = bool(sign_outgoing)
        self._check = type(mav).check_signature
        s = mav.signing
        if streams is not None:
            s.stream_timestamps = streams
        s.link_id = int(link_id)
        self.set_key(key, timestamp)

    @classmethod
    def install(cls, mav: Any, cfg: SigningConfig, *, accept_unsigned: Callable[[int], bool] | None = None,
                **kw: Any) -> SignatureGate:
        """A gate for ``cfg``: unsigned frames refused when ``cfg.require_signed``, else all taken
        (unless ``accept_unsigned`` decides)."""
        if accept_unsigned is None and not cfg.require_signed:
            accept_unsigned = _all_unsigned_accepted
        return cls(mav, cfg.key, cfg.link_id, cfg.initial_timestamp,
                   accept_unsigned=accept_unsigned, **kw)

    # ------------------------------------------------------------------ state

    @property
    def key(self) -> bytes:
        return bytes(self.mav.signing.secret_key)

    @property
    def timestamp(self) -> int:
        """The time stamp the next signed frame carries."""
        return int(self.mav.signing.timestamp)

    def set_key(self, key: bytes, timestamp: int) -> None:
        """(Re)start signing with ``key`` and ``timestamp`` (SETUP_SIGNING); the time stamp
        only moves forward."""
        if len(key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(key)}")
        s = self.mav.signing
        s.secret_key = bytes(key)
        s.timestamp = max(int(s.timestamp), min(max(int(timestamp), 0), _TS_MAX))
        s.sign_outgoing = self._sign_outgoing
        s.allow_unsigned_callback = self._allow
        # pymavlink's parser calls self.check_signature(...): ours wraps it (see the module doc)
        self.mav.check_signature = self._check_signature

    def advance(self, timestamp: int) -> None:
        """Move our time stamp up to ``timestamp`` (never back): keeps it with the clock."""
        s = self.mav.signing
        if timestamp > s.timestamp:
            s.timestamp = min(int(timestamp), _TS_MAX)

    def uninstall(self) -> None:
        """Stop signing and verifying on ``mav`` (a blank SETUP_SIGNING)."""
        s = self.mav.signing
        s.secret_key = None
        s.sign_outgoing = False
        s.allow_unsigned_callback = None
        self.mav.__dict__.pop("check_signature", None)

    @property
    def counts(self) -> dict[str, int]:
        return {"unsigned": self.unsigned, "bad_signature": self.bad_signature,
                "replayed": self.replayed}

    @staticmethod
    def refused(bad_data: Any) -> bool:
        """Whether a BAD_DATA message from the parser is a frame this gate refused."""
        return getattr(bad_data, "reason", "") == _REJECTION

    # ------------------------------------------------------------------ parser hooks

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        mav = self.mav
        # Is the signature itself right? (pymavlink answers only "accepted or not".) Only then
        # may pymavlink's check record the stream's time stamp; it rejects replays.
        digest = hashlib.sha256(mav.signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            self._pending = "bad_signature"
            return False
        if self._check(mav, msgbuf, src_system, src_component):
            return True
        self._pending = "replayed"
        return False

    def _allow(self, _mav: Any, msg_id: int) -> bool:
        reason, self._pending = self._pending, None
        if reason == "bad_signature":
            self.bad_signature += 1
            return False
        if reason == "replayed":
            self.replayed += 1
            return False
        if self.accept_unsigned(msg_id):
            self.unsigned_accepted += 1
            return True
        self.unsigned += 1
        return False
