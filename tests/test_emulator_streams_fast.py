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
    # the solo packet goes alone at once; 600 + 600 + 600 > 1400 sends the first two when the
    # third comes; the rest after the last packet, per (link, address) in first-seen order
    assert got == [("offboard", b"s", a), ("offboard", b"x" * 600 + b"y" * 600, a),
                   ("offboard", b"z" * 600 + b"w", a), ("gcs", b"g", b)]
