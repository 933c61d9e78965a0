"""MAVLink framing on bytes: a fast MAVLink 2 packer and a frame walker. Pure: no sockets, no clock.

pymavlink is the codec (field layout, CRC extra, the X.25 CRC); this module only does what it
offers no cheap public call for:

- :func:`encode`: a pymavlink message as one MAVLink 2 frame (unsigned), byte-identical to
  ``msg.pack(mav)`` with ``mav.seq, mav.srcSystem, mav.srcComponent = seq, sysid, compid``, about
  3x cheaper (no header object, no CRC object, no per-message state). The payload comes from
  the generated class's own ``unpacker`` and field tables; the emulator packs a few thousand
  messages per simulated second with it. Signed frames: use pymavlink's ``pack``.
- :func:`iter_frames`: split a byte buffer (a datagram, a log record, a stream) into MAVLink 1/2
  frames without decoding their payloads: message id, system and component id, sequence,
  payload bytes, length. Garbage between frames is skipped and a truncated frame at the end
  ends the walk, the way pymavlink's parser (with ``robust_parsing``) frames a stream: a frame
  is trusted for its length byte, and ``Frame.ok`` says whether its CRC (and MAVLink 2
  incompatibility flags) check out.

Written by hand because pymavlink's parser decodes every payload into a message object (too
slow for the bench's wire tap and the emulator's per-datagram peek) and its packer builds
several objects per frame.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from operator import attrgetter
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as _mavlink2

__all__ = ["CRC_EXTRA", "MAGIC_V1", "MAGIC_V2", "Frame", "crc16", "encode", "first_frame",
           "iter_frames", "pack_v2"]

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_V1_OVERHEAD = 8            # stx len seq sys comp msgid + crc(2)
_V2_OVERHEAD = 12           # stx len incompat compat seq sys comp msgid(3) + crc(2)
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01

#: CRC extra byte of every message of the ``common`` dialect, by message id.
CRC_EXTRA: dict[int, int] = {mid: cls.crc_extra for mid, cls in _mavlink2.mavlink_map.items()}

_HDR_V2_NO_MAGIC = struct.Struct("<BBBBBBHB")
_MAGIC_V2_BYTE = bytes((MAGIC_V2,))
_CRC = struct.Struct("<H")
_MCRF4XX: Callable[[bytes, int], int] | None = getattr(_mavlink2, "mcrf4xx", None)


def crc16(data: bytes) -> int:
    """X.25 / MCRF4XX CRC-16 of ``data`` as MAVLink computes it (seed 0xFFFF), via pymavlink."""
    if _MCRF4XX is not None:
        return _MCRF4XX(data, 0xFFFF)
    return _mavlink2.x25crc(data).crc          # pragma: no cover - fastcrc missing


# --------------------------------------------------------------------------- packing


def pack_v2(msgid: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
    """One unsigned MAVLink 2 frame of ``payload`` (trailing zero bytes trimmed, at least one kept).

    Parameters
    ----------
    msgid : int
        Message id (24 bit).
    crc_extra : int
        The message's CRC extra byte (``CRC_EXTRA[msgid]``).
    payload : bytes
        The full, untrimmed wire payload.
    seq, sysid, compid : int
        Sequence number (0-255), sender system id, sender component id.
    """
    return _frame_v2(msgid, bytes((crc_extra,)), payload, seq, sysid, compid)


def _frame_v2(msgid: int, extra: bytes, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
    body = payload.rstrip(b"\x00") or payload[:1]
    head = _HDR_V2_NO_MAGIC.pack(len(body), 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16)
    data = head + body
    return _MAGIC_V2_BYTE + data + _CRC.pack(crc16(data + extra))


def _payload_getter(msg: Any) -> Callable[[Any], bytes]:
    """``msg -> payload bytes`` for ``type(msg)``, a generated pymavlink class, as its ``pack`` does.

    Wire order is ``ordered_fieldnames``; ``char[N]`` fields go as their raw bytes (``_NAME_raw``
    in pymavlink >= 2.4.42, the attribute itself before), other arrays element by element
    (``array_lengths``), into the class's ``unpacker`` (a ``struct.Struct``).
    """
    cls = type(msg)
    names = list(cls.ordered_fieldnames)
    lengths = list(getattr(cls, "array_lengths", None) or [0] * len(names))
    ftype = dict(zip(cls.fieldnames, cls.fieldtypes))
    packer = cls.unpacker.pack
    attrs: list[str] = []
    segments: list[tuple[int, int, int]] = []    # (scalars lo, hi, then array index or -1)
    lo = 0
    for i, (name, n) in enumerate(zip(names, lengths)):
        if ftype.get(name) == "char":
            raw = f"_{name}_raw"
            attrs.append(raw if hasattr(msg, raw) else name)
        else:
            attrs.append(name)
            if n:
                segments.append((lo, i, i))
                lo = i + 1
    get = attrgetter(*attrs) if len(attrs) > 1 else (lambda m, _a=attrgetter(attrs[0]): (_a(m),))
    if not segments:
        return lambda msg: packer(*get(msg))
    segments.append((lo, len(attrs), -1))

    def payload(msg: Any) -> bytes:
        vals = get(msg)
        flat: list[Any] = []
        for a, b, arr in segments:
            flat += vals[a:b]
            if arr >= 0:
                flat += vals[arr]
        return packer(*flat)

    return payload


_PLAN: dict[type, tuple[Callable[[Any], bytes], bytes]] = {}


def encode(msg: Any, seq: int, sysid: int, compid: int) -> bytes:
    """``msg`` (a generated pymavlink ``MAVLink_*_message``) as one unsigned MAVLink 2 frame.

    Byte-identical to pymavlink's ``msg.pack(mav)`` for an unsigned ``mav`` with that sequence
    number and source ids. Does not touch ``msg``.
    """
    cls = type(msg)
    plan = _PLAN.get(cls)
    if plan is None:
        plan = _PLAN[cls] = (_payload_getter(msg), bytes((cls.crc_extra,)))
    return _frame_v2(cls.id, plan[1], plan[0](msg), seq, sysid, compid)


# --------------------------------------------------------------------------- walking


class Frame(NamedTuple):
    """One MAVLink frame found in a buffer (its payload is not decoded)."""

    offset: int          #: index of the start byte in the buffer
    length: int          #: whole frame [bytes]: header, payload, CRC, signature
    version: int         #: 1 or 2
    msgid: int
    sysid: int
    compid: int
    seq: int
    payload: bytes       #: as on the wire (MAVLink 2: trailing zeros trimmed)
    signed: bool
    ok: bool | None      #: CRC and flags check out; None: message id unknown to the dialect


def _frame_at(data: bytes, i: int, n: int, check: bool) -> Frame | None:
    """The frame starting at ``data[i]`` (a magic byte), or None if it is truncated."""
    if i + 3 > n:
        return None
    plen = data[i + 1]
    if data[i] == MAGIC_V2:
        flags = data[i + 2]
        signed = bool(flags & _IFLAG_SIGNED)
        size = _V2_OVERHEAD + plen + (_SIGNATURE_LEN if signed else 0)
        if i + size > n:
            return None
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        sysid, compid, seq = data[i + 5], data[i + 6], data[i + 4]
        start, version = i + 10, 2
        flags_ok = not flags & ~_IFLAG_SIGNED
    else:
        size = _V1_OVERHEAD + plen
        if i + size > n:
            return None
        msgid, sysid, compid, seq = data[i + 5], data[i + 3], data[i + 4], data[i + 2]
        start, version, signed, flags_ok = i + 6, 1, False, True
    end = start + plen
    ok: bool | None = None
    if check:
        extra = CRC_EXTRA.get(msgid)
        if extra is not None:
            crc = data[end] | data[end + 1] << 8
            ok = flags_ok and crc == crc16(bytes(data[i + 1:end]) + bytes((extra,)))
        elif not flags_ok:
            ok = False
    return Frame(i, size, version, msgid, sysid, compid, seq, bytes(data[start:end]), signed, ok)


def iter_frames(data: bytes | bytearray | memoryview, check: bool = True) -> Iterator[Frame]:
    """Every MAVLink 1/2 frame in ``data``, in order, framed as pymavlink's robust parser does.

    Bytes that are not a frame start are skipped; a frame that runs past the end of ``data``
    ends the walk (nothing after it is reported). A frame with a bad CRC is still consumed whole
    (its length byte is trusted) and yielded with ``ok = False``; filter on ``ok`` to keep only
    what pymavlink would decode. ``check=False`` skips the CRC and flag checks (``ok`` is then
    always None): the cheapest walk, for counting and peeking at headers.
    """
    n = len(data)
    i = 0
    while i < n:
        b = data[i]
        if b != MAGIC_V2 and b != MAGIC_V1:
            i += 1
            continue
        f = _frame_at(data, i, n, check)
        if f is None:
            return
        yield f
        i += f.length


def first_frame(data: bytes | bytearray | memoryview, check: bool = True) -> Frame | None:
    """The first frame of ``data`` (see :func:`iter_frames`), or None."""
    return next(iter_frames(data, check), None)
