"""The plant's written-out hot paths give the bits of the code they replace.

``Plant._integrate`` (the antx plant's RK4 with its accelerations written into the stages) is
``rigid_body.rk4_step`` with ``Plant._accel``'s closure, and ``RateLoop.update`` in the air is
``_rate_axis`` per axis: compared bit for bit (``==`` on the floats, NaN handled by repr) on
random states, inputs and winds, saturated and NaN errors included.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from antx_offboard.files import load_model
from antx_offboard.paths import default_model_path
from antx_offboard.sim import Plant, PlantParams
from antx_offboard.sim.plant import RateLoop, _rate_axis
from antx_offboard.sim.rigid_body import rk4_step

PLANT = Plant(load_model(default_model_path()), PlantParams(dt_s=1.0 / 250.0))
f = st.floats(-3.0, 3.0, allow_nan=False)
unit = st.floats(-1.0, 1.0, allow_nan=False)


def _bits(xs):
    return [repr(x) for x in xs]


@settings(max_examples=300, deadline=None)
@given(st.lists(f, min_size=9, max_size=9), st.lists(unit, min_size=4, max_size=4),
       st.tuples(unit, unit, unit, st.floats(0.0, 1.0)), st.tuples(f, f, f),
       st.sampled_from([1.0 / 250.0, 1.0 / 500.0, 1.0 / 1000.0]))
def test_integrate_is_rk4_step_with_the_accel_closure(xs, q, act, wb, dt):
    n = math.sqrt(sum(x * x for x in q)) or 1.0
    s = PLANT.state
    s.x, s.y, s.z, s.u, s.v, s.w, s.p, s.q, s.r = xs
    s.qw, s.qx, s.qy, s.qz = (x / n for x in q)
    want = rk4_step((s.x, s.y, s.z, s.u, s.v, s.w, s.p, s.q, s.r, s.qw, s.qx, s.qy, s.qz),
                    PLANT._accel(act, wb), dt, PLANT.g)
    assert _bits(PLANT._integrate(act, wb, dt)) == _bits(want)


def _reference_update(loop: RateLoop, rate, sp, dt, landed):
    prev = loop._prev_rate or rate
    loop._prev_rate = rate
    integ = loop.integral
    out = []
    for i in range(3):
        o, integ[i] = _rate_axis(loop._k[i], sp[i] - rate[i], (rate[i] - prev[i]) / dt, integ[i], dt, landed)
        out.append(o)
    return tuple(out)


big = st.one_of(st.floats(-50.0, 50.0, allow_nan=False), st.just(float("nan")), st.just(0.0), st.just(-0.0))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.tuples(big, big, big), st.tuples(big, big, big), st.booleans()),
                min_size=1, max_size=6),
       st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3))
def test_rate_loop_update_is_rate_axis_per_axis(steps, integ0):
    fast, ref = RateLoop(PLANT.rate_loop.gains), RateLoop(PLANT.rate_loop.gains)
    fast.integral, ref.integral = list(integ0), list(integ0)
    for rate, sp, landed in steps:
        got = fast.update(rate, sp, 0.004, landed)
        want = _reference_update(ref, rate, sp, 0.004, landed)
        assert _bits(got) == _bits(want)
        assert _bits(fast.integral) == _bits(ref.integral)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.lists(f, min_size=12, max_size=12))
def test_measure_draws_what_twelve_gauss_calls_draw(seed, cached, xs):
    # the stdlib is the reference: gauss(0, sigma) per value, yaw first (wrapped), as measure's
    # docstring orders them; with a cached variate (an odd number of gauss calls before) too
    import random

    from antx_offboard.geometry import wrap_pi
    from antx_offboard.sim import NoiseParams
    from antx_offboard.sim.plant import measure
    from antx_offboard.state import VehicleState

    truth = VehicleState(1.0, *xs)
    noise = NoiseParams()
    a, b = random.Random(seed), random.Random(seed)
    if cached:
        a.gauss(0.0, 1.0)
        b.gauss(0.0, 1.0)
    got = measure(truth, a, noise)
    sig = [noise.attitude_rad] * 3 + [noise.rate_rad_s] * 3 + [noise.position_m] * 3 + [noise.velocity_m_s] * 3
    order = ["yaw_rad", "roll_rad", "pitch_rad", "p_rad_s", "q_rad_s", "r_rad_s", "x_m", "y_m", "z_m",
             "vx_m_s", "vy_m_s", "vz_m_s"]
    for name, sigma in zip(order, sig):
        want = getattr(truth, name) + b.gauss(0.0, sigma)
        if name == "yaw_rad":
            want = wrap_pi(want)
        assert repr(getattr(got, name)) == repr(want), name
    assert a.getstate() == b.getstate()
