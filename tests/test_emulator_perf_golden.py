"""Every datagram of whole in-process lockstep flights is what it was before the emulator's
per-frame work was cut (issue #15): no behaviour change, to the bit.

``bench.bench_emulator.fly_in_process`` flies each of ``SCENARIOS`` (both vehicles, 250 and
500 Hz physics, PX4's default streams and the daemon's, rate / attitude / position / velocity /
torque setpoints, take-off, land, RTL, a mode-switch fault, loss, delay, corruption, drop,
a battery sag, gusts and turbulence, model mismatch, signing) with a synthetic wall clock, and
hashes every datagram the core sends (link, address, bytes), then its stats and the vehicle's
snapshot as JSON.

GOLDEN was computed on main at 1a3a929 (before any change of this round) with the project's
venv (CPython 3.11.7, pymavlink and numpy as installed, x86_64 Linux):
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
    "bench": "aba011650b8bf4155b81f6f41fb71df7f04c5fd58c80d1363a6171256604854c",
    "antx_default": "c51d9a68dbdba0c94d4cc863b22be140f8ce76ba08b2ddc04bce51192ef0f96d",
    "antx_daemon": "293e7bdaf5e8b4a8b097cb2b93fedcb6ec9d3170c30b74b7e8d4e6a278ad0a3c",
    "sih_modes": "8f573d1d7e836eee87f365a3d2e8780f73ecfeab50e9a7d0bf17f5655b0e3dce",
    "antx_delay_corrupt": "551876afe2ddd0972dad7e26362149cd7a955ebd0fe428fc2e4d95d98255511e",
    "antx_signed": "d1711962fb9fd7e8e1ee19de1e76bd90d01695aed34e39452cacde291a35568c",
    "sih_500_daemon": "d8c3db8cf0f4e6aa02f08f8b0ccc9b797fb3337ecd168cba93243a423d63ac46",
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
