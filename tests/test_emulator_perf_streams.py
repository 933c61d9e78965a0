"""The stream scheduler's shortcut (``Link.every_step``: while none of the other streams is due,
only the streams due about every step are walked) sends what the walk of every stream sends:
the same datagrams, step by step, under random SET_MESSAGE_INTERVAL changes (on, off, faster,
slower, capped) on both links and both vehicles."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from antx_offboard.emulator.server import EmulatorConfig, build_core, datagrams
from antx_offboard.emulator.streams import DEFAULT_RATES

NAMES = sorted(set(DEFAULT_RATES["onboard"]) | {"ACTUATOR_OUTPUT_STATUS"})
change = st.tuples(st.integers(0, 299), st.sampled_from(("offboard", "gcs")), st.sampled_from(NAMES),
                   st.sampled_from((-1.0, 0.0, 0.001, 0.004, 0.005, 0.02, 0.1, 1.0)))


def _fly(vehicle: str, rate_hz: float, changes, always_full: bool) -> list:
    core = build_core(EmulatorConfig(vehicle=vehicle, rate_hz=rate_hz, seed=2), ("127.0.0.1", 1),
                      ("127.0.0.1", 2))
    core.start(0)
    out = []
    for k in range(300):
        for at, link, name, interval in changes:
            if at == k:
                lk = core.links[link]
                lk.set_interval(name, lk.default_interval(name) if interval == 0.0 else interval,
                                core.vehicle.t_s)
        if always_full:
            for lk in core.links.values():
                lk.next_due_rest = -float("inf")          # the walk of every stream, each step
        core.step(k)
        out.append(datagrams(core.drain()))
    return out


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(("antx", "sih_quadx")), st.sampled_from((250.0, 500.0)),
       st.lists(change, max_size=12))
def test_shortcut_sends_what_the_full_walk_sends(vehicle, rate_hz, changes):
    changes = [(0, "offboard", "ATTITUDE", 0.001)] + changes       # a stream due every step
    assert _fly(vehicle, rate_hz, changes, False) == _fly(vehicle, rate_hz, changes, True)
