"""Every datagram of whole in-process lockstep flights is what it was before the emulator's
per-frame work was cut (issue #15): no behaviour change, to the bit.

``bench.bench_emulator.fly_in_process`` flies each of ``SCENARIOS`` (both vehicles, 250 and
500 Hz physics, PX4's default streams and the daemon's, rate / attitude / position / velocity /
torque setpoints, take-off, land, RTL, a mode-switch fault, loss, delay, corruption, drop,
a battery sag, gusts and turbulence, model mismatch, signing) with a synthetic wall clock, and
hashes every datagram the core sends (link, address, bytes), then its stats and the vehicle's
snapshot as JSON.

GOLDEN was computed on main at 1a3a929 (before any change of this round) with one change of
behaviour in: the parameter server's CA_ROTORn_PZ (PX4's default 0, which the daemon reads; the
PARAM_VALUE counts and indices change), with the project's venv (CPython 3.11.7, pymavlink and numpy as installed, x86_64 Linux):
``PYTHONPATH=$PWD python -c "from bench.bench_emulator import fly_in_process as f, SCENARIOS as S;
[print(n, f(n)['digest']) for n in S]"``. The floats of the plant, the noise and the telemetry
come from CPython and libm on this platform; on another one the digests may differ without a
change of the code (the second test, which needs no golden, still holds there).

The second test is independent of those digests: the same flight with every message framed by
pymavlink's own ``pack`` (the reference codec; no ``streams.PAYLOADS`` fast path, no
``link.framing.encode``) gives the same digest.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from antx_offboard.emulator import core as core_mod
from bench.bench_emulator import SCENARIOS, fly_in_process

GOLDEN = {
    "bench": "69f181bd2383d6efd8170a466bdf8a1e3f6fc45692949630c82569bcfe8b0032",
    "antx_default": "9cfcb0b5eb8e7ed2631da23a9439807f7c95433a5d1feb524857091be6b975a5",
    "antx_daemon": "bb6e487dadc809f6576e39cfaf365b183277d7093e5c2bc582f0023addb2ff67",
    "sih_modes": "b0d22e0f28090315dfdd42c9ab862d3c96ed8326be525d3d1e946814ca15c5a1",
    "antx_delay_corrupt": "32664e20ecfff75589df6be5c05a43fe4433c8fbf7a2ce1f3fe426331cd3351a",
    "antx_signed": "b5b524fa71a12bbe26518a9583d1cef4113fd64370a5a548f9e77b6ad4880fdd",
    "sih_500_daemon": "e4c8e74d89c158ff3456a09fea47516c3a809b0c2f3a7a83946409f3548c4847",
}


def test_every_scenario_has_a_golden_digest():
    assert set(GOLDEN) == set(SCENARIOS)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_lockstep_flight_datagrams_match_main(name):
    r = fly_in_process(name)
    assert r["steps"] >= 1500 and r["setpoints"] >= 1000, r      # a flight, not an idle start-up
    assert not r["vehicle"]["landed"]
    assert r["digest"] == GOLDEN[name]


def _pymavlink_encode(msg, seq: int, sysid: int, compid: int) -> bytes:
    mav = M.MAVLink(None, sysid, compid)
    mav.seq = seq
    return bytes(msg.pack(mav))


@pytest.mark.parametrize("name", ["antx_default", "antx_daemon", "sih_500_daemon"])
def test_lockstep_flight_datagrams_match_pymavlinks_framing(name, monkeypatch):
    fast = fly_in_process(name)["digest"]
    monkeypatch.setattr(core_mod, "PAYLOADS", {})
    monkeypatch.setattr(core_mod, "encode", _pymavlink_encode)
    assert fly_in_process(name)["digest"] == fast
