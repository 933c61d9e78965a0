"""Flight log: writer throughput, file size per minute at 250 Hz, post-flight tool times.

Uses the synthetic 250 Hz flight of ``tests/flightlog_fixtures.py`` (every topic the daemon
writes, raw MAVLink both ways, a longitudinal sweep), repeated to the requested length:

- ``writer_msgs_per_s``: sustained messages/s of the writer process (JSON encode + MCAP
  chunking + zstd + file writes), writing a 60 s flight as fast as the producer can hand it over;
  ``producer_write_us``: mean wall time of one ``write()`` call meanwhile (what the control loop
  pays); ``writer_cpu_pct_at_250hz``: the writer's share of one core for a real-time 250 Hz
  flight, estimated from the two.
- ``caller_write_us`` / ``caller_write_cpu_us``: wall and CPU time of one ``write()`` in the
  caller when the writer keeps up (a real-time-like stream: 1 s of flight, then a pause), and
  ``daemon_cpu_pct_at_250hz`` / ``writer_proc_cpu_pct_at_250hz``: the CPU share of one core in
  the daemon's process (our calls) and in the writer process (its CPU time from
  ``RUSAGE_CHILDREN``) for a real-time 250 Hz flight; ``daemon_cpu_share_pct``: the daemon's
  part of the logging CPU.
- ``mb_per_min_250hz``: file size per minute of flight (10-minute flight by default).
- ``export_csv_s`` / ``export_mat_s`` (and ``_per_min``): ``log export`` of that flight;
  ``info_s``, ``plot_s``: ``log info`` / ``log plot``; ``*_cpu_s``: the same in process CPU time
  (stable when the machine is busy; ``load_avg_1min`` says how busy it was).

    python bench/bench_flightlog.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

_TESTS = Path(__file__).resolve().parents[1] / "tests"
if str(_TESTS) not in sys.path:
    sys.path.insert(0, str(_TESTS))

import flightlog_fixtures as fx

from antx_offboard.config import LogConfig
from antx_offboard.flightlog.writer import FlightLog

__all__ = ["run"]


def _write(path: Path, events: list, queue_size: int) -> tuple[float, float, object]:
    log = FlightLog(path, fx.METADATA, LogConfig(queue_size=queue_size), start_time=fx.START)
    t_put = 0.0
    t0 = time.perf_counter()
    for kind, name, msg, lt, pt in events:
        a = time.perf_counter()
        if kind == "raw":
            log.write_raw(name, msg, lt, pt)
        else:
            log.write(name, msg, lt, pt)
        t_put += time.perf_counter() - a
    stats = log.finish(timeout_s=600)
    return time.perf_counter() - t0, t_put, stats


def _caller_cost(path: Path, events: list) -> dict:
    """Caller-side cost per write() when the writer keeps up, and the CPU of both processes."""
    import resource

    per_s = len(events) / 20.0  # the synthetic flight is 20 s long
    block = max(1, int(per_s / 10))  # 0.1 s of flight per burst
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    log = FlightLog(path, fx.METADATA, LogConfig(queue_size=len(events) + 10), start_time=fx.START)
    wall = cpu = 0.0
    for i in range(0, len(events), block):
        a, c = time.perf_counter(), time.process_time()
        for kind, name, msg, lt, pt in events[i:i + block]:
            if kind == "raw":
                log.write_raw(name, msg, lt, pt)
            else:
                log.write(name, msg, lt, pt)
        wall += time.perf_counter() - a
        cpu += time.process_time() - c
        log.flush(10.0)  # let the writer catch up (the real loop is paced by the clock)
    stats = log.finish(timeout_s=600)
    assert stats.messages_dropped == 0 and stats.error is None, stats
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    child_cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    n = len(events)
    rate = n / 20.0  # messages per second of the 250 Hz flight
    out = {"caller_write_us": wall / n * 1e6, "caller_write_cpu_us": cpu / n * 1e6,
           "writer_proc_cpu_us_per_msg": child_cpu / n * 1e6}
    out["daemon_cpu_pct_at_250hz"] = 100.0 * rate * cpu / n
    out["writer_proc_cpu_pct_at_250hz"] = 100.0 * rate * child_cpu / n
    out["daemon_cpu_share_pct"] = 100.0 * cpu / max(1e-12, cpu + child_cpu)
    return out


def _long_flight(minutes: float) -> list:
    """``minutes`` of flight: the 20 s synthetic flight's stream repeated with shifted times."""
    block = list(fx.flight_events(20.0))
    body = [e for e in block if e[1] != "/flight/summary"]
    summary = next(e for e in block if e[1] == "/flight/summary")
    reps = max(1, round(minutes * 60 / 20.0))
    out = []
    for r in range(reps):
        dt = r * 20 * 10**9
        out.extend((k, n, m, lt + dt, pt + dt) for k, n, m, lt, pt in body)
    k, n, m, lt, pt = summary
    out.append((k, n, dict(m, duration_s=reps * 20.0), lt + (reps - 1) * 20 * 10**9,
                pt + (reps - 1) * 20 * 10**9))
    return out


def run(minutes: float = 10.0) -> dict:
    from antx_offboard.flightlog.export import export_log
    from antx_offboard.flightlog.info import log_info
    from antx_offboard.flightlog.plot import plot_log

    out: dict = {}
    with tempfile.TemporaryDirectory() as td:
        d = Path(td)
        # writer throughput on a 60 s flight
        ev = _long_flight(1.0)
        wall, put, stats = _write(d / "throughput.mcap", ev, len(ev) + 10)
        assert stats.messages_dropped == 0 and stats.error is None, stats
        out["writer_msgs_per_s"] = len(ev) / wall
        out["producer_write_us"] = put / len(ev) * 1e6
        flight_s = 60.0
        out["msgs_per_s_of_flight_250hz"] = len(ev) / flight_s
        out["writer_cpu_pct_at_250hz"] = 100.0 * out["msgs_per_s_of_flight_250hz"] / \
            out["writer_msgs_per_s"]

        # the daemon's messages hold builtin floats (the fixture's numpy scalars pickle ~20x
        # slower): the caller's cost as the daemon pays it
        from antx_offboard.flightlog.writer import _plain

        plain = [(k, n, m if k == "raw" else _plain(m), lt, pt)
                 for k, n, m, lt, pt in fx.flight_events(20.0)]
        out.update(_caller_cost(d / "caller.mcap", plain))

        # a long flight for size and post-flight tools
        ev = _long_flight(minutes)
        flight_min = (ev[-1][3] - ev[0][3]) / 60e9
        p = d / "20251213T115640Z_long_sweep.mcap"
        _write(p, ev, len(ev) + 10)
        out["flight_min"] = flight_min
        out["messages"] = len(ev)
        out["mb_per_min_250hz"] = p.stat().st_size / 1e6 / flight_min
        del ev
        t, c = time.perf_counter(), time.process_time()
        log_info(p)
        out["info_s"] = time.perf_counter() - t
        out["info_cpu_s"] = time.process_time() - c
        for fmt in ("csv", "mat"):
            t, c = time.perf_counter(), time.process_time()
            res = export_log(p, fmt, d / fmt)
            s = time.perf_counter() - t
            out[f"export_{fmt}_s"] = s
            out[f"export_{fmt}_cpu_s"] = time.process_time() - c
            out[f"export_{fmt}_s_per_min"] = s / flight_min
            out[f"{fmt}_mb_per_min"] = sum(f.stat().st_size for f in res.files) / 1e6 / flight_min
        t, c = time.perf_counter(), time.process_time()
        plot_log(p, d / "png")
        out["plot_s"] = time.perf_counter() - t
        out["plot_cpu_s"] = time.process_time() - c
        out["load_avg_1min"] = os.getloadavg()[0]  # wall times above are only as good as this
    return out


_UNITS = {
    "writer_msgs_per_s": "msg/s", "producer_write_us": "us", "msgs_per_s_of_flight_250hz": "msg/s",
    "writer_cpu_pct_at_250hz": "% core", "flight_min": "min", "messages": "",
    "mb_per_min_250hz": "MB/min", "info_s": "s", "export_csv_s": "s",
    "export_csv_s_per_min": "s/min", "csv_mb_per_min": "MB/min", "export_mat_s": "s",
    "export_mat_s_per_min": "s/min", "mat_mb_per_min": "MB/min", "plot_s": "s",
    "info_cpu_s": "s CPU", "export_csv_cpu_s": "s CPU", "export_mat_cpu_s": "s CPU",
    "plot_cpu_s": "s CPU", "load_avg_1min": "", "caller_write_us": "us",
    "caller_write_cpu_us": "us CPU", "writer_proc_cpu_us_per_msg": "us CPU",
    "daemon_cpu_pct_at_250hz": "% core", "writer_proc_cpu_pct_at_250hz": "% core",
    "daemon_cpu_share_pct": "%",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the long flight")
    args = ap.parse_args()
    res = run(args.minutes)
    print("| flight log | value | unit |\n|---|---:|---|")
    for k, v in res.items():
        print(f"| {k} | {v:,.2f} | {_UNITS.get(k, '')} |" if isinstance(v, float)
              else f"| {k} | {v} | {_UNITS.get(k, '')} |")


if __name__ == "__main__":
    main()
