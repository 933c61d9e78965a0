"""MAVLink FTP server of the emulator: PX4 v1.14's ``MavlinkFTP`` over a read-only virtual tree.

Pure: no sockets, no files, no clock. ``FtpServer.handle(payload)`` takes the 251-byte ``payload``
field of one FILE_TRANSFER_PROTOCOL (#110) request and returns the payloads of the replies, in
order (one, or for a BurstReadFile the whole burst). The caller sends each one back as a
FILE_TRANSFER_PROTOCOL from the autopilot's own system/component id with ``target_network = 0``
and ``target_system``/``target_component`` = the requester's ``srcSystem``/``srcComponent``, and
only hands over requests for which ``addressed_to_us`` holds.

Written by hand: no maintained Python package implements the server side of MAVLink FTP
(pymavlink's ``mavftp`` is a client; the tests drive this server with it).

Followed, function by function (PX4-Autopilot ``src/modules/mavlink/mavlink_ftp.cpp`` and ``.h``,
read at PX4/PX4-Autopilot@85e60904e810939752623b4c9c2fa305504a73e4 and in the v1.14-line copy;
``PX4_ROOTFSDIR`` from ``px4_platform_common/defines.h``; ``crc32part`` from NuttX ``crc32``):

- ``handle_message``: a request is processed iff ``target_system`` is ours or 0 and
  ``target_component`` is ours or 0; the reply goes to ``msg->sysid``/``msg->compid``.
- ``_process_request``: ``size > kMaxDataLength`` (239) -> NAK InvalidDataSize before anything
  else; a request whose ``seq_number + 1`` equals the sequence number of the cached last reply
  is a resend and gets that reply again (the comparison is in ``int``, so it never matches
  across the 65535 -> 0 wrap); otherwise the opcode is dispatched, unknown ones -> NAK
  UnknownCommand. The reply is the request edited in place: ``seq_number + 1``,
  ``req_opcode`` = request opcode, ``opcode`` = 128 (ACK) / 129 (NAK); a NAK has ``size`` 1 and
  ``data[0]`` = error code, or ``size`` 2 and ``data[1]`` = errno for FailErrno. Before the
  error code goes out, errno EEXIST turns *any* error into FileExists (8) and errno ENOENT turns
  FailErrno into FileNotFound (10) - with the *last* errno the server stored, which some paths
  never set (CalcFileCRC32's failed open, POSIX TruncateFile, Rename without a new path,
  WriteFile's failed seek, a failed burst read): those report whatever errno came before,
  as PX4 does. ``session``, ``burst_complete``, ``padding`` and ``offset`` are echoed.
- ``_reply``: a reply of at most 4 data bytes is cached for resends; the data after ``size`` is
  zeroed so that MAVLink 2 trims it.
- ``_workList``: ``"." + path`` is opened (``PX4_ROOTFSDIR`` is "." on POSIX, the SITL rootfs
  is the working directory, so "/log" is "./log" and a path without a leading "/" such as
  "@PARAM/param.pck" becomes ".@PARAM/param.pck", an entry that does not exist). A path that is
  no directory -> NAK FileNotFound. ``offset`` entries are skipped, then entries are packed as
  ``"F<name>\\t<size>\\0"``, ``"D<name>\\0"``, and ``"S\\0"`` for "." and ".." (PX4 counts and
  sends them), while ``offset + len + 2 <= 239``; nothing left at ``offset != 0`` -> NAK EOF.
- ``_workOpen``: one session only (id 0): another open while a file is open -> NAK
  NoSessionsAvailable; a missing file -> FileNotFound; ACK ``session`` 0, ``size`` 4, ``data`` =
  file size (u32 LE).
- ``_workRead``: ``session != 0`` or no open file -> NAK InvalidSession; ``offset >= file size``
  -> NAK EOF; else ACK with up to ``size`` bytes from ``offset``.
- ``_workBurst`` + ``send``: ``session != 0`` with no open file -> NAK InvalidSession; otherwise
  no direct reply but a stream of ACKs (``req_opcode`` 15, ``session`` 0, ``seq_number`` =
  request + 1, + 2, ..., 239 bytes each whatever was asked, ``offset`` advancing, target = the
  requester) ending with a NAK EOF once ``offset >= file size``. PX4 pauses a burst with
  ``burst_complete = 1`` when its TX buffer runs low after more than 35000 bytes; here a burst
  always stops after the packet that passes 35000 bytes (deterministic stand-in), and the client
  asks for the next one.
- ``_workTerminate``: ``session != 0`` or nothing open -> NAK InvalidSession; ``_workReset``:
  closes the file, always ACK. ``kCmdNone``: ACK, the request echoed.
- ``_workCalcFileCRC32``: ACK ``size`` 4, ``data`` = ``crc32part`` (NuttX/PX4 ``crc32.h``:
  reflected polynomial 0xEDB88320, start value 0, no final XOR) of the whole file.
- ``send``: a session idle for more than 10 s is closed (only if ``handle`` is given ``now_s``).

PX4 versions: this is the single-session server of PX4 v1.13 to v1.15 (``ReadFile`` returns at
most ``size`` bytes, unused reply data zeroed, ``_validatePathIsWritable`` active on NuttX only);
PX4-Autopilot@85e60904 is the same server before those two changes. Newer ``main`` has several
sessions, serves ``@PARAM/param.pck`` and ``@MAV_LOG`` and adds ListDirectoryWithTime; v1.14 -
what the emulator emulates, and what MAVProxy met in SIH - answers ``@PARAM/param.pck`` with
NAK FileNotFound at once, and MAVProxy falls back to PARAM_REQUEST_LIST.
The protocol itself: https://mavlink.io/en/services/ftp.html (mavlink-devguide en/services/ftp.md).

Where the emulator differs from PX4 SITL (on purpose, it has no storage of its own):

- The tree is read-only and what the caller gives (default: ``px4_sitl_rootfs()``, the SITL
  working directory with an empty ``log/``, since the emulator writes no ULog). A write is
  answered as PX4 on Linux answers it on a read-only mount: NAK FailErrno with the errno
  Linux gives (EROFS 30; ENOENT/ENOTDIR for a missing parent, EEXIST for CreateDirectory of an
  existing entry, EISDIR for opening a directory for writing, EBADF for writing to the read
  session).
- Entries are listed ".", "..", then by name (PX4 lists in ``readdir`` order, which depends on
  the file system); a directory has the size 4096 (ext4) and, as on Linux, opens for reading
  but fails to read with EISDIR.
- A path that leaves the tree through ".." is not found (PX4 would reach the host file system).
- A resent reply is the cached reply as first sent (PX4 v1.14 sends the 254-byte message from
  its 19-byte cache, reading past it).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence

from ..errors import ConfigError

__all__ = [
    "ACK", "DATA_OFFSET", "DIR_SIZE", "HEADER", "MAX_DATA", "NAK", "PAYLOAD_LEN",
    "Err", "FtpServer", "Op", "VirtualFs", "addressed_to_us", "crc32part", "px4_sitl_rootfs",
]

PAYLOAD_LEN = 251                   # FILE_TRANSFER_PROTOCOL.payload
HEADER = struct.Struct("<HBBBBBBI")  # seq_number session opcode size req_opcode burst_complete padding offset
DATA_OFFSET = HEADER.size           # 12
MAX_DATA = PAYLOAD_LEN - DATA_OFFSET  # kMaxDataLength = 239
ACK, NAK = 128, 129                 # kRspAck, kRspNak
DIR_SIZE = 4096                     # st_size of a directory (ext4, where SITL runs)
BURST_CHUNK = 35000                 # PX4 send(): "perform transfers in 35K chunks"
SESSION_IDLE_S = 10.0               # PX4 send(): "Session was closed without activity"
_PATH_BUF = 239                     # _work_buffer1_len (= kMaxDataLength), with the terminator
_CRC_PATH_BUF = 256                 # _work_buffer2_len, CalcFileCRC32 builds its path there

# Linux errno values (PX4 SITL runs on Linux; the byte goes on the wire as is)
ENOENT, EBADF, EEXIST, ENOTDIR, EISDIR, EROFS = 2, 9, 17, 20, 21, 30


class Op:
    """Opcodes (``MavlinkFTP::Opcode``)."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15


class Err:
    """NAK error codes in ``data[0]`` (``MavlinkFTP::ErrorCode``)."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


# A node of the tree: bytes for a file, a dict (name -> node) for a directory.
_Node = bytes | dict


def addressed_to_us(target_system: int, target_component: int, sysid: int, compid: int) -> bool:
    """PX4's ``handle_message`` test: targeted at our system or 0, and our component or 0."""
    return target_system in (0, sysid) and target_component in (0, compid)


def crc32part(data: bytes, crc: int = 0) -> int:
    """PX4's ``crc32part`` (reflected 0xEDB88320, no inversion), continued from ``crc``.

    zlib's CRC-32 is the same register update framed by two inversions, so it is undone here.
    """
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


class VirtualFs:
    """A read-only tree of directories and files, rooted at the SITL working directory.

    Parameters
    ----------
    files
        Path -> content, paths relative to the root ("log/a.ulg" or "/log/a.ulg"); their
        parent directories exist implicitly.
    dirs
        Further (empty) directories, same path form.
    """

    def __init__(self, files: Mapping[str, bytes] | None = None, dirs: Iterable[str] = ()) -> None:
        self.root: dict = {}
        for d in dirs:
            self._make_dir(_split(d))
        for path, content in (files or {}).items():
            parts = _split(path)
            if not parts:
                raise ConfigError(f"VirtualFs: file path {path!r} has no name")
            parent = self._make_dir(parts[:-1])
            if isinstance(parent.get(parts[-1]), dict):
                raise ConfigError(f"VirtualFs: {path!r} is a directory and a file")
            parent[parts[-1]] = bytes(content)

    def _make_dir(self, parts: list[str]) -> dict:
        node = self.root
        for i, name in enumerate(parts):
            child = node.setdefault(name, {})
            if not isinstance(child, dict):
                raise ConfigError(f"VirtualFs: {'/'.join(parts[:i + 1])!r} is a file and a directory")
            node = child
        return node


def _split(path: str) -> list[str]:
    parts = [p for p in path.split("/") if p not in ("", ".")]
    for p in parts:
        if p == ".." or "\t" in p or "\0" in p or not p.isascii():
            raise ConfigError(f"VirtualFs: bad path component {p!r} in {path!r}")
    return parts


def px4_sitl_rootfs() -> VirtualFs:
    """The default tree: PX4 SITL's working directory with its (here empty) ``log/``."""
    return VirtualFs(dirs=("log",))


class FtpServer:
    """PX4 v1.14's MAVLink FTP server over a read-only ``VirtualFs``; see the module docstring.

    State, as in PX4: at most one open file (session 0), the last errno, the last small reply
    (for resends), and the time of the last request when ``handle`` is given times.
    """

    def __init__(self, fs: VirtualFs | None = None) -> None:
        self.fs = fs if fs is not None else px4_sitl_rootfs()
        self.reset()

    def reset(self) -> None:
        """Back to the state after boot."""
        self._open: _Node | None = None     # the session's file (a dir node is possible, as on Linux)
        self._file_size = 0                 # kept after close, as PX4's _session_info.file_size
        self._errno = 0                     # PX4's _our_errno
        self._last_reply: bytes | None = None
        self._last_access_s: float | None = None

    @property
    def session_open(self) -> bool:
        return self._open is not None

    # ------------------------------------------------------------------ entry point

    def handle(self, payload: bytes | bytearray | Sequence[int], now_s: float | None = None) -> list[bytes]:
        """Process one request payload; return the reply payloads (251 bytes each) in order.

        Parameters
        ----------
        payload
            FILE_TRANSFER_PROTOCOL.payload of the request (shorter input is zero-padded, as
            MAVLink 2 trims trailing zeros).
        now_s
            Optional time of arrival [s], any monotonic clock: a session idle for more than
            10 s is closed first, as PX4 does. ``None``: no idle close.
        """
        p = bytearray(bytes(payload)[:PAYLOAD_LEN].ljust(PAYLOAD_LEN, b"\0"))
        if now_s is not None:
            if (self._open is not None and self._last_access_s is not None
                    and now_s - self._last_access_s > SESSION_IDLE_S):
                self._open = None
                self._last_reply = None
            self._last_access_s = now_s
        seq, session, opcode, size, _, _, _, offset = HEADER.unpack_from(p)
        out: list[bytes] = []
        stream = False
        if size > MAX_DATA:
            err = Err.INVALID_DATA_SIZE
        else:
            last = self._last_reply
            if last is not None and seq + 1 == HEADER.unpack_from(last)[0]:
                return [last]           # our reply got lost and the client asked again
            if opcode == Op.BURST_READ_FILE:
                stream = True
            err = self._dispatch(p, opcode, session, size, offset)
        # "out:" of _process_request
        p[5] = opcode                   # req_opcode
        struct.pack_into("<H", p, 0, (seq + 1) & 0xFFFF)
        if err == Err.NONE:
            p[3] = ACK
        else:
            p[3] = NAK
            p[4] = 1
            if self._errno == EEXIST:
                err = Err.FILE_EXISTS
            elif self._errno == ENOENT and err == Err.FAIL_ERRNO:
                err = Err.FILE_NOT_FOUND
            p[DATA_OFFSET] = err
            if err == Err.FAIL_ERRNO:
                p[4] = 2
                p[DATA_OFFSET + 1] = self._errno & 0xFF
        self._last_reply = None
        if not stream or err != Err.NONE:
            out.append(self._reply(p))
        else:
            out.extend(self._stream(seq, offset))
        return out

    def _reply(self, p: bytearray) -> bytes:
        size = p[4]
        p[DATA_OFFSET + size:] = bytes(MAX_DATA - size)
        reply = bytes(p)
        if size <= 4:
            self._last_reply = reply
        return reply

    # ------------------------------------------------------------------ dispatch

    def _dispatch(self, p: bytearray, opcode: int, session: int, size: int, offset: int) -> int:
        if opcode == Op.NONE:
            return Err.NONE
        if opcode == Op.TERMINATE_SESSION:
            if session != 0 or self._open is None:
                return Err.INVALID_SESSION
            self._open = None
            p[4] = 0
            return Err.NONE
        if opcode == Op.RESET_SESSIONS:
            self._open = None
            p[4] = 0
            return Err.NONE
        if opcode == Op.LIST_DIRECTORY:
            return self._list(p, offset)
        if opcode == Op.OPEN_FILE_RO:
            return self._open_ro(p)
        if opcode in (Op.CREATE_FILE, Op.OPEN_FILE_WO):
            return self._open_wo(p)
        if opcode == Op.READ_FILE:
            return self._read(p, session, size, offset)
        if opcode == Op.BURST_READ_FILE:
            if session != 0 and self._open is None:
                return Err.INVALID_SESSION
            return Err.NONE
        if opcode == Op.WRITE_FILE:
            if session != 0 and self._open is None:
                return Err.INVALID_SESSION
            if self._open is None:
                return Err.FAIL_ERRNO       # lseek(-1) fails; PX4 does not store that errno
            self._errno = EBADF             # write() on the read-only descriptor
            return Err.FAIL_ERRNO
        if opcode == Op.REMOVE_FILE or opcode == Op.REMOVE_DIRECTORY:
            e = self._parent_errno(self._path(p))
            self._errno = e or EROFS        # unlink/rmdir: parent walk, then the mount check
            return Err.FAIL_ERRNO
        if opcode == Op.CREATE_DIRECTORY:
            full = self._path(p)
            e = self._parent_errno(full)
            if not e:
                e = EEXIST if self._lookup(full)[0] is not None else EROFS
            self._errno = e
            return Err.FAIL_ERRNO
        if opcode == Op.TRUNCATE_FILE:
            self._path(p)
            p[4] = 0
            return Err.FAIL_ERRNO           # POSIX branch returns FailErrno without storing errno
        if opcode == Op.RENAME:
            return self._rename(p)
        if opcode == Op.CALC_FILE_CRC32:
            return self._crc(p)
        return Err.UNKNOWN_COMMAND

    # ------------------------------------------------------------------ paths

    def _cstring(self, p: bytearray) -> bytes:
        """``_data_as_cstring``: terminate the data at ``size`` (in place) and return it."""
        size = p[4]
        p[DATA_OFFSET + (size if size < MAX_DATA else MAX_DATA - 1)] = 0
        return bytes(p[DATA_OFFSET:DATA_OFFSET + MAX_DATA]).split(b"\0", 1)[0]

    def _path(self, p: bytearray, buf_len: int = _PATH_BUF) -> str:
        """``_root_dir`` + path, cut to the work buffer as PX4's strncpy does."""
        return ("." + self._cstring(p).decode("latin-1"))[:buf_len - 1]

    def _walk(self, parts: list[str]) -> tuple[_Node | None, int]:
        node: _Node = self.fs.root
        stack: list[_Node] = []
        for name in parts:
            if name in ("", "."):
                if not isinstance(node, dict):
                    return None, ENOTDIR
                continue
            if name == "..":
                if not stack:
                    return None, ENOENT     # outside the emulated tree
                node = stack.pop()
                continue
            if not isinstance(node, dict):
                return None, ENOTDIR
            child = node.get(name)
            if child is None:
                return None, ENOENT
            stack.append(node)
            node = child
        return node, 0

    def _lookup(self, full: str) -> tuple[_Node | None, int]:
        return self._walk(full.split("/"))

    def _parent_errno(self, full: str) -> int:
        parts = full.split("/")
        while len(parts) > 1 and parts[-1] == "":
            parts.pop()
        node, e = self._walk(parts[:-1])
        if e:
            return e
        return 0 if isinstance(node, dict) else ENOTDIR

    # ------------------------------------------------------------------ operations

    def _list(self, p: bytearray, offset: int) -> int:
        node, e = self._lookup(self._path(p))
        if not isinstance(node, dict):
            self._errno = e or ENOTDIR
            return Err.FILE_NOT_FOUND
        entries = [b"S", b"S"]                      # "." and ".."
        for name in sorted(node):
            child = node[name]
            if isinstance(child, dict):
                entries.append(b"D" + name.encode())
            else:
                entries.append(b"F" + name.encode() + b"\t" + str(len(child)).encode())
        n = 0
        err = Err.NONE
        rest = entries[offset:]
        for entry in rest:
            if n + len(entry) + 1 > MAX_DATA:       # offset + nameLen + 2 > kMaxDataLength
                break
            p[DATA_OFFSET + n:DATA_OFFSET + n + len(entry) + 1] = entry + b"\0"
            n += len(entry) + 1
        else:
            self._errno = 0                         # readdir() returned NULL with errno 0
            if offset != 0 and n == 0:
                err = Err.EOF
        p[4] = n
        return err

    def _open_ro(self, p: bytearray) -> int:
        if self._open is not None:
            return Err.NO_SESSIONS_AVAILABLE
        node, e = self._lookup(self._path(p))
        if node is None:
            self._errno = e
            return Err.FAIL_ERRNO
        self._open = node
        self._file_size = DIR_SIZE if isinstance(node, dict) else len(node)
        p[2] = 0
        p[4] = 4
        struct.pack_into("<I", p, DATA_OFFSET, self._file_size)
        return Err.NONE

    def _open_wo(self, p: bytearray) -> int:
        if self._open is not None:
            return Err.NO_SESSIONS_AVAILABLE
        full = self._path(p)
        e = self._parent_errno(full)
        if not e:
            e = EISDIR if isinstance(self._lookup(full)[0], dict) else EROFS
        self._errno = e
        return Err.FAIL_ERRNO

    def _read(self, p: bytearray, session: int, size: int, offset: int) -> int:
        if session != 0 or self._open is None:
            return Err.INVALID_SESSION
        if offset >= self._file_size:
            return Err.EOF
        if isinstance(self._open, dict):
            self._errno = EISDIR
            return Err.FAIL_ERRNO
        chunk = self._open[offset:offset + size]
        p[DATA_OFFSET:DATA_OFFSET + len(chunk)] = chunk
        p[4] = len(chunk)
        return Err.NONE

    def _stream(self, seq: int, offset: int) -> list[bytes]:
        """PX4's ``send()`` for one burst: data ACKs, then a NAK EOF (or a pause at 35000 B)."""
        out: list[bytes] = []
        stream_seq = seq + 1
        sent = 0
        while True:
            p = bytearray(PAYLOAD_LEN)
            HEADER.pack_into(p, 0, stream_seq & 0xFFFF, 0, ACK, 0, Op.BURST_READ_FILE, 0, 0, offset)
            stream_seq += 1
            err = Err.NONE
            if offset >= self._file_size:
                err = Err.EOF
            elif not isinstance(self._open, bytes):
                err = Err.FAIL_ERRNO                # closed (lseek(-1)) or a directory (read())
            if err != Err.NONE:
                p[3] = NAK
                p[4] = 1
                p[DATA_OFFSET] = err
                if err == Err.FAIL_ERRNO:            # errno not stored by PX4 here: the last one
                    p[4] = 2
                    p[DATA_OFFSET + 1] = self._errno & 0xFF
                out.append(self._reply(p))
                return out
            chunk = self._open[offset:offset + MAX_DATA]
            p[DATA_OFFSET:DATA_OFFSET + len(chunk)] = chunk
            p[4] = len(chunk)
            offset += len(chunk)
            sent += len(chunk)
            if sent > BURST_CHUNK:
                p[6] = 1                            # burst_complete: the client asks again
                out.append(self._reply(p))
                return out
            out.append(self._reply(p))

    def _rename(self, p: bytearray) -> int:
        size = p[4]
        raw = self._cstring(p)
        if len(raw) == size:
            return Err.FAIL_ERRNO                   # "no newpath": PX4 sets errno, not _our_errno
        data = bytes(p[DATA_OFFSET:DATA_OFFSET + MAX_DATA])
        new = data[len(raw) + 1:].split(b"\0", 1)[0]
        old_full = ("." + raw.decode("latin-1"))[:_PATH_BUF - 1]
        new_full = ("." + new.decode("latin-1"))[:_CRC_PATH_BUF - 1]
        self._errno = self._parent_errno(old_full) or self._parent_errno(new_full) or EROFS
        return Err.FAIL_ERRNO

    def _crc(self, p: bytearray) -> int:
        node, _ = self._lookup(self._path(p, _CRC_PATH_BUF))
        if node is None:
            return Err.FAIL_ERRNO                   # open() failed; PX4 does not store errno
        if isinstance(node, dict):
            self._errno = EISDIR
            return Err.FAIL_ERRNO
        p[4] = 4
        struct.pack_into("<I", p, DATA_OFFSET, crc32part(node))
        return Err.NONE
