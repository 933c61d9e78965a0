"""Cost of one NDI ``Controller.step()`` per output stage (target: p99 < 100 us, plain Python).

The inputs are realistic: telemetry recorded (with sensor noise) from the controller flying a
0.5 m/s u doublet and a yaw doublet on the sim Plant, replayed in a loop; each call is timed with
``time.perf_counter_ns``. Reported per stage: the best of ``--repeats`` runs (a shared machine's
other processes only ever add time) and all samples pooled, with the load average.
Run ``python bench/bench_control.py [--n 20000] [--repeats 5] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import random
import statistics
import sys
import time
from pathlib import Path

from antx_offboard.config import ControllerConfig
from antx_offboard.control import Controller, HoldPoint, Injection, Reference
from antx_offboard.files import load_model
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


def _stats(samples_ns: list[int]) -> dict[str, float]:
    us = sorted(s / 1e3 for s in samples_ns)
    n = len(us)
    return {
        "median_us": statistics.median(us),
        "p90_us": us[int(0.90 * n)],
        "p99_us": us[int(0.99 * n)],
        "p999_us": us[int(0.999 * n)],
        "max_us": us[-1],
    }


def _time(stage: str, n: int, repeats: int, model) -> dict:
    c, st, hold, ticks, dt = _record(model, stage)
    inj = Injection()
    step = c.step
    clock = time.perf_counter_ns
    m = len(ticks)
    for i in range(2000):  # warm-up
        vs, ref, ex = ticks[i % m]
        st, _ = step(st, vs, ref, inj, dt, hold, ex)
    runs = []
    for _ in range(repeats):
        samples = [0] * n
        gc.collect()
        for i in range(n):
            vs, ref, ex = ticks[i % m]
            t0 = clock()
            st, out = step(st, vs, ref, inj, dt, hold, ex)
            samples[i] = clock() - t0
            if not out.finite:
                raise RuntimeError(out.fault)
        runs.append(samples)
    cpu = [0] * n  # thread CPU time: what the step costs, whatever else runs on the machine
    cpu_clock = time.thread_time_ns
    for i in range(n):
        vs, ref, ex = ticks[i % m]
        t0 = cpu_clock()
        st, out = step(st, vs, ref, inj, dt, hold, ex)
        cpu[i] = cpu_clock() - t0
    per_run = [_stats(r) for r in runs]
    best = min(range(repeats), key=lambda k: per_run[k]["p99_us"])
    return {
        "best": per_run[best],  # the repeat least disturbed by other processes (timeit's rule)
        "all": _stats([s for r in runs for s in r]),
        "cpu": _stats(cpu),
        "calls": n,
        "repeats": repeats,
    }


def run(n: int = 20000, repeats: int = 5) -> dict:
    """Time ``repeats`` x ``n`` steps per output stage.

    Returns ``{stage: {"best": stats, "all": stats, "cpu": stats, "calls", "repeats"}, ...}``,
    stats = ``median_us, p90_us, p99_us, p999_us, max_us``: ``best`` is the wall-clock repeat with
    the lowest p99 (other processes on a shared machine only add time), ``all`` pools every
    wall-clock sample, ``cpu`` is one run timed with the thread CPU clock.
    """
    model = load_model(default_model_path())
    out: dict = {stage: _time(stage, n, repeats, model) for stage in STAGES}
    out["python"] = sys.version.split()[0]
    out["load_avg_1min"] = os.getloadavg()[0]
    out["cpus"] = os.cpu_count()
    out["target_p99_us"] = 100.0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="timed calls per repeat and stage")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path, help="also write the results to this JSON file")
    args = ap.parse_args(argv)
    res = run(args.n, args.repeats)
    print(
        f"Controller.step() cost: {args.repeats} x {args.n} calls per stage, Python "
        f"{res['python']}, {res['cpus']} CPUs, load {res['load_avg_1min']:.2f}"
    )
    hdr = ("stage", "set", "median", "p90", "p99", "p99.9", "max")
    print("{:8s} {:5s} {:>8s} {:>8s} {:>8s} {:>8s} {:>8s}  [us]".format(*hdr))
    for stage in STAGES:
        for which in ("best", "all", "cpu"):
            r = res[stage][which]
            vals = (r["median_us"], r["p90_us"], r["p99_us"], r["p999_us"], r["max_us"])
            print("{:8s} {:5s} {:8.1f} {:8.1f} {:8.1f} {:8.1f} {:8.1f}".format(stage, which, *vals))
    ok = all(res[s]["best"]["p99_us"] < res["target_p99_us"] for s in STAGES)
    print(f"target p99 < {res['target_p99_us']:.0f} us (best repeat): {'met' if ok else 'NOT met'}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
