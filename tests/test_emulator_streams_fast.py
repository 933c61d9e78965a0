"""emulator/streams.PAYLOADS: the high-rate streams framed from their payloads are the frames
pymavlink packs from the builders' messages (``msg.pack``, the reference codec), on both
vehicles, armed and disarmed; server.datagrams batches packets as PX4's UDP transport does."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from antx_offboard.emulator.server import EmulatorConfig, build_core, datagrams
from antx_offboard.emulator.streams import BUILDERS, PAYLOADS
from antx_offboard.link.framing import pack_v2


def _frames_match(vehicle: str) -> int:
    core = build_core(EmulatorConfig(vehicle=vehicle, wind="3@45,turb=0.5"), ("127.0.0.1", 1), ("127.0.0.1", 2))
    v = core.vehicle
    mav = M.MAVLink(None, 1, 1)
    checked = 0
    for k in range(400):
        if k == 300:
            v.plant.set_hover(5.0)
            v.armed = True                    # armed: motor outputs in ACTUATOR_OUTPUT_STATUS
        v.step()
        if k % 37 == 0 or k > 390:
            for name, (msgid, extra, payload) in PAYLOADS.items():
                mav.seq = k % 256
                want = BUILDERS[name](v, core.geo).pack(mav)
                assert pack_v2(msgid, extra, payload(v, core.geo), k % 256, 1, 1) == want, name
                checked += 1
    return checked


def test_fast_payloads_are_pymavlinks_frames_antx():
    assert _frames_match("antx") > 30


def test_fast_payloads_are_pymavlinks_frames_sih_quadx():
    assert _frames_match("sih_quadx") > 30


def test_datagrams_batches_per_link_and_address_up_to_the_mtu():
    a, b = ("127.0.0.1", 1), ("127.0.0.1", 2)
    out = [("offboard", b"x" * 600, a, False), ("gcs", b"g", b, False), ("offboard", b"y" * 600, a, False),
           ("offboard", b"s", a, True), ("offboard", b"z" * 600, a, False), ("offboard", b"w", a, False)]
    got = datagrams(out, mtu=1400)
    # the solo packet goes alone, after the batch before it on its link (the order of the
    # packets per link and address is kept: their sequence numbers never go back); the rest
    # after the last packet, per (link, address) in first-seen order
    assert got == [("offboard", b"x" * 600 + b"y" * 600, a), ("offboard", b"s", a),
                   ("offboard", b"z" * 600 + b"w", a), ("gcs", b"g", b)]
    # the overflow rule still holds: 600 + 600 + 600 > 1400 sends the first two
    got = datagrams([("offboard", b"x" * 600, a, False)] * 3, mtu=1400)
    assert got == [("offboard", b"x" * 1200, a), ("offboard", b"x" * 600, a)]


def test_sequence_numbers_never_go_back_on_the_wire_under_delay_and_corruption():
    # the daemon's link drops a frame whose sequence number goes back (late: it would overwrite
    # newer state); the delayed ATTITUDE, sent alone, used to overtake the HEARTBEAT queued
    # before it, so a daemon behind a 20 ms delay never saw a HEARTBEAT
    from antx_offboard.emulator.faults import parse_fault

    for spec in ("delay:20", "corrupt:10", "delay:20:all"):
        core = build_core(EmulatorConfig(seed=2), ("127.0.0.1", 1), ("127.0.0.1", 2))
        core.add_fault(parse_fault(spec))
        core.start()
        seqs: dict[str, list[int]] = {"offboard": [], "gcs": []}
        parsers = {k: M.MAVLink(None, 0, 0) for k in seqs}
        for p in parsers.values():
            p.robust_parsing = True
        for _ in range(3 * 250):
            core.step()
            for link, data, _addr in datagrams(core.drain()):
                for m in parsers[link].parse_buffer(data) or []:
                    if m.get_msgId() >= 0:       # not BAD_DATA (corrupted frames)
                        seqs[link].append(m.get_seq())
        for link, s in seqs.items():
            assert len(s) > 100, (spec, link)
            back = [(a, b) for a, b in zip(s, s[1:]) if (b - a) & 0xFF >= 128]
            assert back == [], (spec, link, back[:5])
