"""Cost of one safety evaluation (nominal, one event, all tripped) and of the latch update."""

from __future__ import annotations

import math
import timeit

from antx_offboard.config import SafetyLimits
from antx_offboard.safety import NOMINAL, Latch, SafetyInput, evaluate
from antx_offboard.state import VehicleState


def _inp(**kw) -> SafetyInput:
    state = VehicleState(z_m=-3.0, **kw)
    return SafetyInput(now_s=1.0, state=state, attitude_age_s=0.01, position_age_s=0.01,
                       engage_x_m=0.0, engage_y_m=0.0, ground_z_m=0.0, battery_pct=80.0)


def run() -> dict:
    lim = SafetyLimits()
    nominal = _inp(roll_rad=0.05, pitch_rad=-0.04, p_rad_s=0.3, vx_m_s=0.5)
    one = _inp(roll_rad=math.radians(33.0))

    def per_call(fn, n):
        return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6

    s = Latch()
    out = {
        "evaluate_nominal_us": per_call(lambda: evaluate(nominal, lim), 20000),
        "evaluate_one_event_us": per_call(lambda: evaluate(one, lim), 5000),
        "latch_update_us": per_call(lambda: s.update(NOMINAL), 20000),
    }
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k:28s} {v:8.2f}")
