"""Cost of one NDI ``Controller.step()`` per output stage (target: p99 < 100 us, plain Python).

The inputs are realistic: telemetry recorded (with sensor noise) from the controller flying a
0.5 m/s u doublet and a yaw doublet on the sim Plant, replayed in a loop; each call is timed with
``time.perf_counter_ns``. Run ``python bench/bench_control.py [--n 20000] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import random
import statistics
import sys
import time
from pathlib import Path

from antx_offboard.config import ControllerConfig
from antx_offboard.control import Controller, HoldPoint, Injection, Reference
from antx_offboard.model import load_model
from antx_offboard.paths import default_model_path
from antx_offboard.sim import NoiseParams, Plant, measure

STAGES = ("rates", "torque")


def _record(model, stage: str, seconds: float = 8.0):
    """(vehicle, reference, excite) per tick of a closed-loop doublet flight."""
    pl = Plant(model)
    pl.set_hover(10.0)
    c = Controller(ControllerConfig(), model, model.hover_thrust, output=stage)
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    st = c.initial_state(vs, hold)
    rng = random.Random(1)
    dt = pl.params.dt_s
    ticks = []
    for k in range(int(seconds / dt)):
        t = k * dt
        a = 0.5 if 1.0 <= t < 4.0 else (-0.5 if 4.0 <= t < 7.0 else 0.0)
        ref = Reference(u_m_s=a, yaw_offset_rad=math.radians(30.0) * a * 2.0)
        excite = 1.0 <= t < 7.0
        vs = measure(pl.vehicle_state(), rng, NoiseParams())
        ticks.append((vs, ref, excite))
        st, out = c.step(st, vs, ref, Injection(), dt, hold, excite)
        cmd = out.command
        if stage == "torque":
            pl.step_torque(cmd.roll, cmd.pitch, cmd.yaw, cmd.thrust)
        else:
            pl.step_rates(cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s, cmd.thrust)
    return c, c.initial_state(ticks[0][0], hold), hold, ticks, dt


def _time(stage: str, n: int, model) -> dict[str, float]:
    c, st, hold, ticks, dt = _record(model, stage)
    inj = Injection()
    step = c.step
    clock = time.perf_counter_ns
    m = len(ticks)
    for i in range(2000):  # warm-up
        vs, ref, ex = ticks[i % m]
        st, _ = step(st, vs, ref, inj, dt, hold, ex)
    samples = [0] * n
    gc.collect()
    for i in range(n):
        vs, ref, ex = ticks[i % m]
        t0 = clock()
        st, out = step(st, vs, ref, inj, dt, hold, ex)
        samples[i] = clock() - t0
        if not out.finite:
            raise RuntimeError(out.fault)
    samples.sort()
    us = [s / 1e3 for s in samples]
    return {
        "median_us": statistics.median(us),
        "p90_us": us[int(0.90 * n)],
        "p99_us": us[int(0.99 * n)],
        "p999_us": us[int(0.999 * n)],
        "max_us": us[-1],
        "calls": n,
    }


def run(n: int = 20000) -> dict:
    """Time ``n`` steps per output stage; returns {stage: {median_us, p90_us, p99_us, ...}}."""
    model = load_model(default_model_path())
    out: dict = {stage: _time(stage, n, model) for stage in STAGES}
    out["python"] = sys.version.split()[0]
    out["target_p99_us"] = 100.0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="timed calls per stage")
    ap.add_argument("--json", type=Path, help="also write the results to this JSON file")
    args = ap.parse_args(argv)
    res = run(args.n)
    print(f"Controller.step() cost, {args.n} calls per stage, Python {res['python']}")
    print(f"{'stage':8s} {'median':>9s} {'p90':>9s} {'p99':>9s} {'p99.9':>9s} {'max':>9s}   [us]")
    for stage in STAGES:
        r = res[stage]
        print(
            f"{stage:8s} {r['median_us']:9.1f} {r['p90_us']:9.1f} {r['p99_us']:9.1f} "
            f"{r['p999_us']:9.1f} {r['max_us']:9.1f}"
        )
    ok = all(res[s]["p99_us"] < res["target_p99_us"] for s in STAGES)
    print(f"target p99 < {res['target_p99_us']:.0f} us: {'met' if ok else 'NOT met'}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
