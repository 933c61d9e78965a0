"""The emulator's MAVLink FTP server, driven by pymavlink's own FTP client (pymavlink.mavftp).

The client talks to ``FtpServer`` through real MAVLink 2 bytes (pymavlink encoder -> parser ->
server -> encoder -> parser), with no sockets. Its clock is simulated: a receive that finds
nothing advances it by the receive time-out, as a blocking receive would wait, so time-outs are
deterministic and cost no wall time. Reply bytes are pinned by hand from the PX4 payload layout:
seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8,
offset u32, data[239]; ACK 128, NAK 129.
"""

from __future__ import annotations

import logging
import struct
from collections import deque
from types import SimpleNamespace

import pytest
from pymavlink import mavftp
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.mavftp import FtpError
from pymavlink.mavftp_op import FTP_OP

from antx_offboard.emulator.ftp import (
    ACK,
    MAX_DATA,
    NAK,
    PAYLOAD_LEN,
    Err,
    FtpServer,
    Op,
    VirtualFs,
    addressed_to_us,
    crc32part,
    px4_sitl_rootfs,
)
from antx_offboard.errors import ConfigError

SYSID, COMPID = 1, 1            # the emulated autopilot
GCS_SYS, GCS_COMP = 255, 190    # the client (MAVProxy's ids)


# ---------------------------------------------------------------------- helpers

def request(seq: int, opcode: int, data: bytes = b"", session: int = 0, offset: int = 0,
            size: int | None = None) -> bytes:
    """A request payload packed by pymavlink's FTP_OP (the third-party encoding)."""
    op = FTP_OP(seq, session, opcode, len(data) if size is None else size, 0, 0, offset,
                bytearray(data))
    return bytes(op.pack()).ljust(PAYLOAD_LEN, b"\0")


def reply(seq: int, opcode: int, req_opcode: int, data: bytes = b"", session: int = 0,
          offset: int = 0, burst_complete: int = 0, size: int | None = None) -> bytes:
    """The reply payload written out by hand, field by field."""
    n = len(data) if size is None else size
    head = (seq.to_bytes(2, "little") + bytes([session, opcode, n, req_opcode, burst_complete, 0])
            + offset.to_bytes(4, "little"))
    return (head + data).ljust(PAYLOAD_LEN, b"\0")


def nak(seq: int, req_opcode: int, *error: int, session: int = 0, offset: int = 0) -> bytes:
    return reply(seq, NAK, req_opcode, bytes(error), session=session, offset=offset)


class SimClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def time(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(dt, 0.0)


class _Sink:
    def __init__(self, write) -> None:
        self.write = write


class LoopLink:
    """What MAVFTP uses of a mavutil connection, looped through an FtpServer in process."""

    def __init__(self, server: FtpServer, clock: SimClock, answer: bool = True) -> None:
        self.server = server
        self.clock = clock
        self.answer = answer
        self.source_system, self.source_component = GCS_SYS, GCS_COMP
        self.mav = mavlink2.MAVLink(_Sink(self._to_vehicle), GCS_SYS, GCS_COMP)
        self._vehicle_rx = mavlink2.MAVLink(None, SYSID, COMPID)
        self._vehicle_rx.robust_parsing = True
        self._vehicle_tx = mavlink2.MAVLink(_Sink(self._to_gcs), SYSID, COMPID)
        self._gcs_rx = mavlink2.MAVLink(None, GCS_SYS, GCS_COMP)
        self._gcs_rx.robust_parsing = True
        self.inbox: deque = deque()
        self.requests: list[tuple[float, tuple]] = []     # (sim time, header) as received
        self.replies: list[bytes] = []

    def _to_vehicle(self, buf: bytes) -> None:
        for msg in self._vehicle_rx.parse_buffer(bytes(buf)) or []:
            assert msg.get_type() == "FILE_TRANSFER_PROTOCOL"
            payload = bytes(msg.payload)
            self.requests.append((self.clock.t, struct.unpack_from("<HBBBBBBI", payload)))
            if not self.answer or not addressed_to_us(msg.target_system, msg.target_component,
                                                      SYSID, COMPID):
                continue
            for out in self.server.handle(payload, self.clock.t):
                self.replies.append(out)
                self._vehicle_tx.file_transfer_protocol_send(0, msg.get_srcSystem(),
                                                             msg.get_srcComponent(), out)

    def _to_gcs(self, buf: bytes) -> None:
        self.inbox.extend(self._gcs_rx.parse_buffer(bytes(buf)) or [])

    def recv_match(self, type=None, blocking=False, timeout=None):
        if self.inbox:
            return self.inbox.popleft()
        self.clock.sleep(timeout or 0.0)
        return None

    def opcodes(self) -> list[int]:
        return [h[2] for _, h in self.requests]


@pytest.fixture
def clock(monkeypatch) -> SimClock:
    c = SimClock()
    monkeypatch.setattr(mavftp, "time", SimpleNamespace(time=c.time, sleep=c.sleep))
    return c


def client(server: FtpServer, clock: SimClock, answer: bool = True) -> tuple[mavftp.MAVFTP, LoopLink]:
    link = LoopLink(server, clock, answer)
    return mavftp.MAVFTP(link, SYSID, COMPID), link


# ---------------------------------------------------------------------- byte layout, by hand

def test_reset_sessions_is_acked_with_no_data():
    out = FtpServer().handle(request(0, Op.RESET_SESSIONS))
    assert out == [bytes([1, 0, 0, 128, 0, 2, 0, 0, 0, 0, 0, 0]) + bytes(MAX_DATA)]


def test_param_pck_is_file_not_found_as_px4_v114_answers_it():
    # "." + "@PARAM/param.pck" does not exist -> open() ENOENT -> FailErrno remapped to
    # FileNotFound (10), one data byte; the path bytes of the request are zeroed
    out = FtpServer().handle(request(7, Op.OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1"))
    expected = bytes([8, 0, 0, 129, 1, 4, 0, 0, 0, 0, 0, 0, 10]) + bytes(MAX_DATA - 1)
    assert out == [expected]


def test_list_root_of_the_sitl_rootfs():
    srv = FtpServer(px4_sitl_rootfs())
    # "." and ".." go out as "S" entries and count for the offset, as readdir() gives them
    assert srv.handle(request(3, Op.LIST_DIRECTORY, b"/")) == [
        reply(4, ACK, Op.LIST_DIRECTORY, b"S\0S\0Dlog\0")]
    assert srv.handle(request(4, Op.LIST_DIRECTORY, b"/", offset=3)) == [
        nak(5, Op.LIST_DIRECTORY, Err.EOF, offset=3)]


def test_list_an_empty_directory_and_a_missing_one():
    srv = FtpServer()
    assert srv.handle(request(0, Op.LIST_DIRECTORY, b"/log")) == [
        reply(1, ACK, Op.LIST_DIRECTORY, b"S\0S\0")]
    assert srv.handle(request(1, Op.LIST_DIRECTORY, b"/log", offset=2)) == [
        nak(2, Op.LIST_DIRECTORY, Err.EOF, offset=2)]
    assert srv.handle(request(2, Op.LIST_DIRECTORY, b"/fs/microsd/log")) == [
        nak(3, Op.LIST_DIRECTORY, Err.FILE_NOT_FOUND)]


def test_list_packs_entries_up_to_239_bytes_then_continues_at_the_offset():
    names = [f"f{i:02d}.txt" for i in range(30)]                     # "Ff00.txt\t1\0": 11 bytes
    srv = FtpServer(VirtualFs({f"d/{n}": b"x" for n in names}))
    first = srv.handle(request(0, Op.LIST_DIRECTORY, b"/d"))[0]
    # 4 bytes of "S\0S\0", then 21 entries of 11 bytes = 235; a 22nd would need 246 > 239
    entries = b"S\0S\0" + b"".join(b"F" + n.encode() + b"\t1\0" for n in names[:21])
    assert first == reply(1, ACK, Op.LIST_DIRECTORY, entries)
    second = srv.handle(request(1, Op.LIST_DIRECTORY, b"/d", offset=23))[0]
    assert second == reply(2, ACK, Op.LIST_DIRECTORY,
                           b"".join(b"F" + n.encode() + b"\t1\0" for n in names[21:]), offset=23)


def test_open_read_terminate_by_hand():
    content = bytes(range(256)) * 2                                  # 512 bytes
    srv = FtpServer(VirtualFs({"etc/blob.bin": content}))
    assert srv.handle(request(0, Op.OPEN_FILE_RO, b"/etc/blob.bin", session=3)) == [
        reply(1, ACK, Op.OPEN_FILE_RO, (512).to_bytes(4, "little"), session=0)]
    # ReadFile returns at most `size` bytes from `offset`
    assert srv.handle(request(1, Op.READ_FILE, session=0, offset=500, size=100)) == [
        reply(2, ACK, Op.READ_FILE, content[500:512], offset=500)]
    assert srv.handle(request(2, Op.READ_FILE, session=0, offset=512, size=100)) == [
        nak(3, Op.READ_FILE, Err.EOF, offset=512)]
    assert srv.handle(request(3, Op.READ_FILE, session=1, offset=0, size=10)) == [
        nak(4, Op.READ_FILE, Err.INVALID_SESSION, session=1)]
    assert srv.handle(request(4, Op.TERMINATE_SESSION)) == [reply(5, ACK, Op.TERMINATE_SESSION)]
    assert srv.handle(request(5, Op.TERMINATE_SESSION)) == [
        nak(6, Op.TERMINATE_SESSION, Err.INVALID_SESSION)]


def test_burst_streams_239_byte_acks_then_nak_eof():
    content = bytes((7 * i) & 0xFF for i in range(1000))
    srv = FtpServer(VirtualFs({"x.bin": content}))
    srv.handle(request(10, Op.OPEN_FILE_RO, b"/x.bin"))
    out = srv.handle(request(11, Op.BURST_READ_FILE, size=80))       # the size asked is ignored
    offsets = [0, 239, 478, 717, 956]
    expected = [reply(12 + k, ACK, Op.BURST_READ_FILE, content[o:o + 239], offset=o)
                for k, o in enumerate(offsets)]
    expected.append(nak(17, Op.BURST_READ_FILE, Err.EOF, offset=1000))
    assert out == expected


def test_burst_pauses_after_35000_bytes_with_burst_complete():
    content = bytes(40000)
    srv = FtpServer(VirtualFs({"big.bin": content}))
    srv.handle(request(0, Op.OPEN_FILE_RO, b"/big.bin"))
    out = srv.handle(request(1, Op.BURST_READ_FILE))
    # 146 * 239 = 34894 <= 35000 < 147 * 239 = 35133
    assert len(out) == 147
    assert [o[6] for o in out] == [0] * 146 + [1]
    assert out[-1] == reply(2 + 146, ACK, Op.BURST_READ_FILE, bytes(239), offset=146 * 239,
                            burst_complete=1)


def test_a_repeated_seq_number_gets_the_same_reply_again():
    srv = FtpServer(VirtualFs({"a.txt": b"abc"}))
    first = srv.handle(request(10, Op.OPEN_FILE_RO, b"/a.txt"))
    # the ACK got lost, the client sends the same request again: no second open, same ACK
    assert srv.handle(request(10, Op.OPEN_FILE_RO, b"/a.txt")) == first
    assert srv.handle(request(11, Op.OPEN_FILE_RO, b"/a.txt")) == [
        nak(12, Op.OPEN_FILE_RO, Err.NO_SESSIONS_AVAILABLE)]


def test_the_resend_check_misses_at_the_seq_wrap_as_in_px4():
    srv = FtpServer(VirtualFs({"a.txt": b"abc"}))
    assert srv.handle(request(65535, Op.OPEN_FILE_RO, b"/a.txt")) == [
        reply(0, ACK, Op.OPEN_FILE_RO, (3).to_bytes(4, "little"))]
    # 65535 + 1 != 0 in PX4's int comparison: processed again
    assert srv.handle(request(65535, Op.OPEN_FILE_RO, b"/a.txt")) == [
        nak(0, Op.OPEN_FILE_RO, Err.NO_SESSIONS_AVAILABLE)]


def test_writes_on_the_read_only_tree_are_naked_with_linux_errnos():
    srv = FtpServer()
    fail_errno, erofs = Err.FAIL_ERRNO, 30
    assert srv.handle(request(0, Op.CREATE_FILE, b"/log/new.txt")) == [
        nak(1, Op.CREATE_FILE, fail_errno, erofs)]
    assert srv.handle(request(1, Op.OPEN_FILE_WO, b"/nodir/new.txt")) == [
        nak(2, Op.OPEN_FILE_WO, Err.FILE_NOT_FOUND)]                 # ENOENT remapped
    assert srv.handle(request(2, Op.OPEN_FILE_WO, b"/log")) == [
        nak(3, Op.OPEN_FILE_WO, fail_errno, 21)]                     # EISDIR
    assert srv.handle(request(3, Op.REMOVE_FILE, b"/log/x")) == [
        nak(4, Op.REMOVE_FILE, fail_errno, erofs)]
    assert srv.handle(request(4, Op.REMOVE_DIRECTORY, b"/log")) == [
        nak(5, Op.REMOVE_DIRECTORY, fail_errno, erofs)]
    assert srv.handle(request(5, Op.RENAME, b"/log\0/log2")) == [
        nak(6, Op.RENAME, fail_errno, erofs)]
    assert srv.handle(request(6, Op.CREATE_DIRECTORY, b"/log2")) == [
        nak(7, Op.CREATE_DIRECTORY, fail_errno, erofs)]
    assert srv.handle(request(7, Op.WRITE_FILE, b"data", session=1)) == [
        nak(8, Op.WRITE_FILE, Err.INVALID_SESSION, session=1)]
    assert srv.handle(request(8, Op.CREATE_DIRECTORY, b"/log")) == [
        nak(9, Op.CREATE_DIRECTORY, Err.FILE_EXISTS)]                # EEXIST remapped


def test_the_stored_errno_colours_later_naks_as_in_px4():
    # PX4 remaps on its last stored errno: after EEXIST every NAK reads FileExists until
    # another errno is stored (ListDirectory's end of readdir stores 0)
    srv = FtpServer()
    srv.handle(request(0, Op.CREATE_DIRECTORY, b"/log"))
    assert srv.handle(request(1, Op.READ_FILE, size=10)) == [nak(2, Op.READ_FILE, Err.FILE_EXISTS)]
    srv.handle(request(2, Op.LIST_DIRECTORY, b"/"))
    assert srv.handle(request(3, Op.READ_FILE, size=10)) == [
        nak(4, Op.READ_FILE, Err.INVALID_SESSION)]


def test_unknown_opcode_bad_size_and_none():
    srv = FtpServer()
    assert srv.handle(request(0, 99)) == [nak(1, 99, Err.UNKNOWN_COMMAND)]
    assert srv.handle(request(1, Op.LIST_DIRECTORY, b"/", size=240)) == [
        nak(2, Op.LIST_DIRECTORY, Err.INVALID_DATA_SIZE)]
    # kCmdNone: always ACKed, the request echoed (data beyond `size` zeroed)
    assert srv.handle(request(2, Op.NONE, b"hi\0junk", size=2, offset=9)) == [
        reply(3, ACK, Op.NONE, b"hi", offset=9)]


def _crc_reference(data: bytes) -> int:
    """Bit by bit: reflected polynomial 0xEDB88320, register starting at 0, no final XOR."""
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


def test_crc32_is_px4s_crc32part():
    content = b"123456789" * 50
    assert crc32part(content) == _crc_reference(content)
    assert crc32part(content[200:], crc32part(content[:200])) == _crc_reference(content)
    srv = FtpServer(VirtualFs({"c.txt": content}))
    assert srv.handle(request(0, Op.CALC_FILE_CRC32, b"/c.txt")) == [
        reply(1, ACK, Op.CALC_FILE_CRC32, _crc_reference(content).to_bytes(4, "little"))]


def test_an_idle_session_closes_after_10_s():
    srv = FtpServer(VirtualFs({"a.txt": b"abc"}))
    srv.handle(request(0, Op.OPEN_FILE_RO, b"/a.txt"), now_s=100.0)
    assert srv.handle(request(1, Op.READ_FILE, size=3), now_s=109.0)[0][3] == ACK
    assert srv.handle(request(2, Op.READ_FILE, size=3), now_s=119.5) == [
        nak(3, Op.READ_FILE, Err.INVALID_SESSION)]


def test_addressing_is_px4s():
    assert addressed_to_us(1, 1, 1, 1) and addressed_to_us(0, 0, 1, 1)
    assert addressed_to_us(1, 0, 1, 1) and addressed_to_us(0, 1, 1, 1)
    assert not addressed_to_us(2, 1, 1, 1) and not addressed_to_us(1, 191, 1, 1)


def test_bad_trees_are_refused():
    with pytest.raises(ConfigError, match="a.txt"):
        VirtualFs({"a.txt": b"x", "a.txt/b": b"y"})
    with pytest.raises(ConfigError, match=r"\.\."):
        VirtualFs({"../etc/passwd": b""})


# ---------------------------------------------------------------------- pymavlink's client

def test_pymavlink_lists_the_root_and_a_directory(clock):
    srv = FtpServer(VirtualFs({"etc/extras.txt": b"hello\n"}, dirs=("log",)))
    ftp, _ = client(srv, clock)
    ret = ftp.cmd_list(["/"])
    assert ret.error_code == FtpError.Success
    assert sorted((e.name, e.is_dir) for e in ret.directory_listing) == [("etc", True), ("log", True)]
    ret = ftp.cmd_list(["/etc"])
    assert [(e.name, e.is_dir, e.size_b) for e in ret.directory_listing] == [("extras.txt", False, 6)]
    assert clock.t == 1000.0                    # every answer came at once: no time-out waited


def test_pymavlink_reads_a_file_by_burst(clock):
    content = bytes((31 * i + 7) & 0xFF for i in range(5000))
    ftp, link = client(FtpServer(VirtualFs({"log/flight.ulg": content})), clock)
    assert ftp.read("/log/flight.ulg", len(content)) == content
    assert link.opcodes() == [Op.RESET_SESSIONS, Op.OPEN_FILE_RO, Op.BURST_READ_FILE,
                              Op.TERMINATE_SESSION]
    assert not ftp_server_session(link)
    assert clock.t - 1000.0 < 0.01              # only the client's 0.1 ms loop pauses: no wait


def test_pymavlink_reads_a_file_longer_than_one_burst(clock):
    content = bytes((13 * i) & 0xFF for i in range(40000))
    ftp, link = client(FtpServer(VirtualFs({"big.bin": content})), clock)
    assert ftp.read("/big.bin", len(content)) == content
    assert link.opcodes().count(Op.BURST_READ_FILE) == 2          # paused once at 35133 bytes


def ftp_server_session(link: LoopLink) -> bool:
    return link.server.session_open


def test_pymavlink_gives_up_on_param_pck_at_the_first_reply(clock, caplog):
    """MAVProxy's first request: the NAK comes at once, the client drops FTP and falls back."""
    ftp, link = client(FtpServer(), clock)
    got: list = []
    t_ask = clock.t
    ftp.cmd_get(["@PARAM/param.pck?withdefaults=1"], callback=lambda fh: got.append((clock.t, fh)))
    with caplog.at_level(logging.INFO):
        ret = ftp.process_ftp_reply("OpenFileRO")
    assert ret.error_code == FtpError.FileNotFound
    assert got == [(t_ask, None)]               # told "no file" with no time passed
    assert link.opcodes() == [Op.RESET_SESSIONS, Op.OPEN_FILE_RO, Op.TERMINATE_SESSION]
    assert link.replies[1] == nak(link.requests[1][1][0] + 1, Op.OPEN_FILE_RO, Err.FILE_NOT_FOUND)


def test_without_an_answer_the_client_waits_out_its_retries(clock):
    """What the emulator did before: the request goes unanswered, the client gives up late."""
    ftp, link = client(FtpServer(), clock, answer=False)
    got: list = []
    t_ask = clock.t
    ftp.cmd_get(["@PARAM/param.pck"], callback=lambda fh: got.append((clock.t, fh)))
    ftp.process_ftp_reply("OpenFileRO")
    assert len(got) == 1 and got[0][1] is None
    assert got[0][0] - t_ask >= 3.0             # read_retry_time 1 s, two resends, then give up
    assert link.opcodes().count(Op.OPEN_FILE_RO) == 3


def test_pymavlink_crc_rm_and_mkdir(clock):
    content = b"PX4 crc32part\n" * 20
    ftp, link = client(FtpServer(VirtualFs({"etc/c.txt": content}, dirs=("log",))), clock)
    assert ftp.cmd_crc(["/etc/c.txt"]).error_code == FtpError.Success
    assert link.replies[-1][12:16] == _crc_reference(content).to_bytes(4, "little")
    ret = ftp.cmd_rm(["/etc/c.txt"])
    assert (ret.error_code, ret.system_error) == (FtpError.FailErrno, 30)
    assert ftp.cmd_mkdir(["/log"]).error_code == FtpError.FileExists


# ---------------------------------------------------------------------- over UDP, the real emulator

def test_the_emulator_answers_ftp_on_its_gcs_port():
    """MAVProxy's first request, through the running emulator: pymavlink's MAVFTP on a real UDP
    connection gets "file not found" for @PARAM/param.pck (so it falls back to
    PARAM_REQUEST_LIST at once) and lists the SITL root."""
    from e2e import free_udp_port
    from pymavlink import mavutil

    from antx_offboard.emulator import EmulatorConfig, EmulatorThread

    gcs_port, off_port = free_udp_port(), free_udp_port()
    master = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255,
                                        source_component=190)
    emu = EmulatorThread(EmulatorConfig(lockstep=False, offboard_port=off_port, gcs_port=gcs_port,
                                        bind_offboard_port=0, bind_gcs_port=0, seed=3)).start()
    try:
        assert master.wait_heartbeat(timeout=10) is not None
        ftp = mavftp.MAVFTP(master, SYSID, COMPID)
        got: list = []
        ftp.cmd_get(["@PARAM/param.pck?withdefaults=1"], callback=got.append)
        ret = ftp.process_ftp_reply("OpenFileRO", timeout=5)
        assert ret.error_code == FtpError.FileNotFound
        assert got == [None]
        assert ftp.cmd_list(["/"]).error_code == FtpError.Success
        assert [e.name for e in ftp.list_result if e.name not in (".", "..")] == ["log"]
    finally:
        emu.stop()
        master.close()
