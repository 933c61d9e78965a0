"""The benchmark harness: ``python -m bench`` (or ``python bench/run.py``). Not part of the tests.

Runs every row on this machine in a few minutes (``--quick``: the headline rows in < 3 minutes),
writes ``bench/results.json`` and prints Markdown tables, the first one the headline: each of
issue 15's targets against its baseline measured in the same run (``report.headline``). This
module only orchestrates: the rows are in ``rows.py``, the wire tap in ``tap.py``, CPU / memory
sampling in ``procstats.py``, the emulator launcher in ``emulator.py`` and the tables in
``report.py``. Rows:

1. control core: one controller step with safety and sequencer (``bench/bench_control.py``)
   and one safety evaluation (``bench/bench_safety.py``);
2. closed loop over UDP against the emulator in real time at 100/250/500/1000 Hz: our daemon as
   users run it (``antx-offboard fly --connect udpin://0.0.0.0:PORT --takeoff --json``);
3. the same attitude-rate + thrust stream from the Python floor (a bare pymavlink asyncio loop,
   ``bench/pymavlink_floor.py``) and from MAVSDK-Python: the native binding (``mavsdk`` >= 4,
   ``bench/mavsdk_client.py``) and the classic gRPC API (``mavsdk-grpc`` + ``mavsdk_server``,
   ``bench/mavsdk_grpc_client.py``, in ``bench/.venv-grpc``, created on first use); per rate,
   the clients fly one after the other;
4. our daemon in lockstep at 1000 Hz: does it keep up (setpoints per vehicle second);
5. emulator real-time factor in lockstep (``bench/bench_emulator.py``) and a full ``long_sweep``
   flown in lockstep (wall time);
6. flight log writer (``bench/bench_flightlog.py``);
7. post-flight ``identify`` / ``analyze`` times;
8. loop CPU vs control rate, and memory of the daemon over a long real-time flight.

How rows 2-4 are measured (the same way for every client): one fresh emulator per run, in real
time at physics rate max(250, target) Hz, streaming to the client's UDP port like PX4 SITL; a
passive raw-socket tap on loopback (``tap.Tap``) records the kernel receive time of every
ATTITUDE sample the emulator's offboard link sends and every setpoint it receives, and the
vehicle's HEARTBEAT mode. The window is the OFFBOARD span (from the heartbeats) minus the first
3 s (climb) and capped at ``--duration``; then a client still flying is stopped. See
``tap.analyse`` / ``tap.analyse_lockstep`` for the figure definitions. CPU % of one core:
utime+stime deltas from /proc of the client's process tree (our daemon includes its log writer,
the gRPC client its mavsdk_server child) over the same window.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
if str(ROOT) not in sys.path:          # ``python bench/run.py``
    sys.path.insert(0, str(ROOT))

from bench.procstats import log, machine
from bench.report import clean, fmt, headline, ratios, table
from bench.rows import (
    closed_loop_run,
    controller_step,
    emulator_row,
    flightlog_row,
    grpc_python,
    lockstep_long_sweep,
    long_flight,
    module_row,
    post_flight,
)
from bench.tap import tap_available

RATES = (100.0, 250.0, 500.0, 1000.0)
QUICK_RATES = (250.0, 500.0)
LOCKSTEP_RATES = (1000.0,)
# --quick: only the headline rows (the rest is skipped; --skip adds to this)
QUICK_SKIP = frozenset({"mavsdk_grpc", "realtime", "ident", "analyze", "campaign", "flightlog", "post_flight",
                        "long_flight", "exports"})
SECTIONS = ("control", "closed_loop", "floor", "mavsdk", "mavsdk_grpc", "lockstep", "emulator", "realtime", "ident",
            "analyze", "campaign", "long_sweep", "exports", "flightlog", "post_flight", "long_flight")
CLIENT_KEYS = (("antx", "closed_loop"), ("floor", "floor"), ("mavsdk", "mavsdk"), ("mavsdk_grpc", "mavsdk_grpc"))


def _rates(text: str, opt: str) -> list[float]:
    try:
        rates = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{opt} {text!r}: expected comma-separated rates in Hz") from None
    if any(not (r > 0) for r in rates):
        raise argparse.ArgumentTypeError(f"{opt} {text!r}: rates must be > 0 Hz")
    return rates


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The options; ``--quick`` fills in its defaults (rates, duration, quiet wait, skips)."""
    p = argparse.ArgumentParser(prog="python -m bench", description="antx-offboard benchmark harness")
    p.add_argument("--quick", action="store_true",
                   help="the headline rows only, in < 3 min: 250 and 500 Hz real time (MAVSDK native at 250 Hz), "
                        "1000 Hz lockstep, 4 s windows, fewer controller calls, emulator 250/250 only; "
                        "no gRPC, memory flight, log export or post-flight rows")
    p.add_argument("--rates", default=None, help="closed-loop real-time target rates [Hz] "
                   "(default 100,250,500,1000; --quick: 250,500)")
    p.add_argument("--lockstep-rates", default=",".join(f"{r:g}" for r in LOCKSTEP_RATES),
                   help="rates our daemon flies in lockstep [Hz] (default 1000)")
    p.add_argument("--duration", type=float, default=None,
                   help="measured seconds per closed-loop run (default 8; --quick: 4)")
    p.add_argument("--long-flight", type=float, default=60.0, metavar="S",
                   help="real-time flight for the memory row [s] (default 60; --full: 600)")
    p.add_argument("--full", action="store_true", help="the full runs: 10-minute memory flight")
    p.add_argument("--skip", default="", help="comma list of sections to skip: " + ",".join(SECTIONS))
    p.add_argument("--quiet-wait", type=float, default=None, metavar="S",
                   help="before each real-time run, wait up to S s for the rest of the machine to be idle "
                        "(< 25 %% of a core; default 30, --quick: 5; 0 = don't wait)")
    p.add_argument("--out", type=Path, default=BENCH / "results.json")
    args = p.parse_args(argv)
    if args.quick and args.full:
        p.error("--quick and --full exclude each other")
    try:
        args.rates = _rates(args.rates, "--rates") if args.rates is not None else list(
            QUICK_RATES if args.quick else RATES)
        args.lockstep_rates = _rates(args.lockstep_rates, "--lockstep-rates")
    except argparse.ArgumentTypeError as e:
        p.error(str(e))
    if args.duration is None:
        args.duration = 4.0 if args.quick else 8.0
    if not args.duration > 0:
        p.error(f"--duration must be > 0 s (got {args.duration:g})")
    if args.quiet_wait is None:
        args.quiet_wait = 5.0 if args.quick else 30.0
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    unknown = skip - set(SECTIONS)
    if unknown:
        p.error(f"--skip: unknown section(s) {', '.join(sorted(unknown))} (known: {', '.join(SECTIONS)})")
    args.skip = skip | (QUICK_SKIP if args.quick else set())
    if args.full:
        args.long_flight = 600.0
    return args


def client_rates(client: str, rates: list[float], quick: bool) -> list[float]:
    """The rates a client is flown at: all of them, but in --quick MAVSDK only at 250 Hz (the CPU
    baseline) when 250 Hz is among them."""
    if quick and client in ("mavsdk", "mavsdk_grpc") and 250.0 in rates:
        return [250.0]
    return list(rates)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rates, skip = args.rates, args.skip
    t_all = time.monotonic()
    res: dict[str, Any] = {
        "machine": machine(), "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "command": "python -m bench " + " ".join(argv if argv is not None else sys.argv[1:]),
        "quick": args.quick, "controller_step_us": {}, "closed_loop": [], "floor": [], "mavsdk": [],
        "mavsdk_grpc": [], "lockstep": [], "ratios": {}, "notes": [],
    }

    def section(name: str, fn, *a, **kw):
        if name.split()[0] in skip:
            return {"note": "skipped (--skip)"}
        log(f"{name} ...")
        t0 = time.monotonic()
        try:
            return fn(*a, **kw)
        except Exception as e:  # noqa: BLE001 - one failing row never loses the others
            log(f"{name} failed: {type(e).__name__}: {e}")
            return {"error": f"{type(e).__name__}: {e}"}
        finally:
            log(f"{name} done in {time.monotonic() - t0:.1f} s")

    res["controller_step_us"] = section("control", controller_step, quick=args.quick)
    if not args.quick:
        res["safety"] = section("control", lambda: module_row("bench_safety"))
    why_no_tap = tap_available()
    if why_no_tap:
        res["notes"].append(f"Closed-loop rows skipped: {why_no_tap}.")
    else:
        gp_fail: list[str] = []
        gpy = grpc_python(gp_fail) if "mavsdk_grpc" not in skip else None
        if "mavsdk_grpc" not in skip and gpy is None:
            res["mavsdk_grpc"] = {"error": "mavsdk-grpc unavailable: " + "; ".join(gp_fail)}
        # per rate, every client one after the other: each comparison is flown minutes apart at most
        for hz in rates:
            for client, key in CLIENT_KEYS:
                if key in skip or hz not in client_rates(client, rates, args.quick):
                    continue
                if client == "mavsdk_grpc" and gpy is None:
                    continue
                row = section(f"{key} {hz:g} Hz", closed_loop_run, client, hz, args.duration, gpy, args.quiet_wait)
                row.setdefault("target_hz", hz)
                res[key].append(row)
                log(f"  -> achieved {fmt(row.get('achieved_hz'))} Hz, misses {fmt(row.get('deadline_miss_pct'), 2)} %, "
                    f"p50 {fmt(row.get('latency_ms_p50'), 3)} ms, p99 {fmt(row.get('latency_ms_p99'), 3)} ms, "
                    f"cpu {fmt(row.get('cpu_pct'))} %, other load {fmt(row.get('background_cpu_pct'))} % "
                    f"{row.get('error', '')}")
        for hz in args.lockstep_rates:
            row = section(f"lockstep {hz:g} Hz", closed_loop_run, "antx", hz, args.duration, None, 0.0, lockstep=True)
            if row.get("note") == "skipped (--skip)":
                break
            row.setdefault("target_hz", hz)
            res["lockstep"].append(row)
            log(f"  -> achieved {fmt(row.get('achieved_hz'))} Hz (vehicle time), keep-up {fmt(row.get('keep_up'), 3)}, "
                f"x{fmt(row.get('realtime_factor'), 2)} real time, cpu {fmt(row.get('cpu_pct'))} % {row.get('error', '')}")
        for key in ("floor", "mavsdk", "mavsdk_grpc"):
            if isinstance(res.get(key), list) and res[key] and res["closed_loop"]:
                res["ratios"][key] = ratios(res["closed_loop"], res[key])
    res["emulator"] = section("emulator", emulator_row, args.quick)
    # the real-time deadline checks that used to be tests (bench/bench_realtime.py)
    res["realtime"] = section("realtime", lambda: module_row("bench_realtime"))
    # identification time vs log length, analysis time vs samples, closed-loop campaigns
    for key in ("ident", "analyze", "campaign"):
        if (BENCH / f"bench_{key}.py").exists() and key not in skip:
            res[f"bench_{key}"] = section(key, lambda key=key: module_row(f"bench_{key}"))
    with tempfile.TemporaryDirectory(prefix="antx-bench-sweep-") as sweep_dir:
        ls = section("long_sweep", lockstep_long_sweep, "exports" not in skip, Path(sweep_dir))
        res["long_sweep_lockstep"] = {k: v for k, v in ls.items() if not k.startswith("_")}
        res["flightlog"] = section("flightlog", lambda: flightlog_row(10.0 if args.full else 2.0))
        res["post_flight"] = section("post_flight", post_flight, ls.get("_log"))
    res["scaling"] = {
        "loop_cpu": [{"target_hz": r["target_hz"], "cpu_pct": r.get("cpu_pct"),
                      "cpu_us_per_tick": (r["cpu_pct"] / 100.0 / r["achieved_hz"] * 1e6)
                      if r.get("cpu_pct") and r.get("achieved_hz") else None}
                     for r in res["closed_loop"] if isinstance(r, dict)] if isinstance(res["closed_loop"], list) else [],
        "long_flight": section("long_flight", long_flight, args.long_flight, 250.0, args.quiet_wait),
    }
    res["total_s"] = time.monotonic() - t_all
    out = clean(res)
    out["headline"] = clean(headline(out))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(table(out))
    print(f"\nWall time of this run: {res['total_s']:.0f} s.")
    log(f"wrote {args.out} in {res['total_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
