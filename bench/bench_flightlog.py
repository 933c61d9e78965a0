"""Flight log: writer throughput, file size per minute at 250 Hz, post-flight tool times.

Uses the synthetic 250 Hz flight of ``tests/flightlog_fixtures.py`` (every topic the daemon
writes, raw MAVLink both ways, a longitudinal sweep), repeated to the requested length. The
records go over as the daemon hands them over: one batch per control tick (``FlightLog.batch``
/ ``commit``: one pickle and one ``os.write`` per tick; a tick starts with its received
datagram); ``*_per_msg`` rows are the message-by-message hand-off (``write()`` without a
batch) for comparison.

- ``writer_msgs_per_s``: sustained messages/s of the writer process (JSON encode + MCAP
  chunking + zstd + file writes), writing a 60 s flight as fast as the producer can hand it over;
  ``producer_write_us``: mean wall time per message in the producer meanwhile (what the control
  loop pays); ``writer_cpu_pct_at_250hz``: the writer's share of one core for a real-time 250 Hz
  flight, estimated from the two.
- ``caller_write_us`` / ``caller_write_cpu_us``: wall and CPU time per message in the caller
  when the writer keeps up (a real-time-like stream: 0.1 s of flight, then a pause),
  ``caller_tick_cpu_us`` / ``writer_proc_cpu_us_per_tick``: CPU per control tick in the caller
  and in the writer process (its CPU time from ``RUSAGE_CHILDREN``), and
  ``daemon_cpu_pct_at_250hz`` / ``writer_proc_cpu_pct_at_250hz``: the CPU share of one core in
  the daemon's process (our calls) and in the writer process for a real-time 250 Hz flight;
  ``daemon_cpu_share_pct``: the daemon's part of the logging CPU. The same with ``_per_msg``:
  without batches.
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


def _is_tick_start(event: tuple) -> bool:
    return event[0] == "raw" and event[1] == "rx"


def _hand_over(log: FlightLog, events: list, batched: bool) -> None:
    """``events`` into ``log``, committed per tick when ``batched`` (as the daemon does)."""
    write, write_raw, commit = log.write, log.write_raw, log.commit
    for i, (kind, name, msg, lt, pt) in enumerate(events):
        if batched and i and kind == "raw" and name == "rx":
            commit()
        if kind == "raw":
            write_raw(name, msg, lt, pt)
        else:
            write(name, msg, lt, pt)
    if batched:
        commit()


def _write(path: Path, events: list, queue_size: int, batched: bool = True
           ) -> tuple[float, float, object]:
    log = FlightLog(path, fx.METADATA, LogConfig(queue_size=queue_size), start_time=fx.START)
    if batched:
        log.batch()
    t0 = time.perf_counter()
    _hand_over(log, events, batched)
    t_put = time.perf_counter() - t0
    stats = log.finish(timeout_s=600)
    return time.perf_counter() - t0, t_put, stats


def _caller_cost(path: Path, events: list, batched: bool = True) -> dict:
    """Caller-side cost when the writer keeps up, and the CPU of both processes."""
    import resource

    per_s = len(events) / 20.0  # the synthetic flight is 20 s long
    block = max(1, int(per_s / 10))  # 0.1 s of flight per burst
    while block < len(events) and not _is_tick_start(events[block]):
        block += 1  # bursts of whole ticks
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    log = FlightLog(path, fx.METADATA, LogConfig(queue_size=len(events) + 10), start_time=fx.START)
    if batched:
        log.batch()
    wall = cpu = 0.0
    i = 0
    while i < len(events):
        j = min(len(events), i + block)
        while j < len(events) and not _is_tick_start(events[j]):
            j += 1
        a, c = time.perf_counter(), time.process_time()
        _hand_over(log, events[i:j], batched)
        wall += time.perf_counter() - a
        cpu += time.process_time() - c
        i = j
        log.flush(10.0)  # let the writer catch up (the real loop is paced by the clock)
    stats = log.finish(timeout_s=600)
    assert stats.messages_dropped == 0 and stats.error is None, stats
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    child_cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    n = len(events)
    ticks = sum(1 for e in events if _is_tick_start(e))
    rate = n / 20.0  # messages per second of the 250 Hz flight
    out = {"caller_write_us": wall / n * 1e6, "caller_write_cpu_us": cpu / n * 1e6,
           "caller_tick_cpu_us": cpu / ticks * 1e6,
           "writer_proc_cpu_us_per_msg": child_cpu / n * 1e6,
           "writer_proc_cpu_us_per_tick": child_cpu / ticks * 1e6}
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
        # the same, message by message (no batches): what the hand-off per tick saves
        out.update({f"{k}_per_msg": v for k, v in
                    _caller_cost(d / "caller_per_msg.mcap", plain, batched=False).items()})
        wall, put, stats = _write(d / "throughput_per_msg.mcap", plain, len(plain) + 10,
                                  batched=False)
        out["writer_msgs_per_s_per_msg"] = len(plain) / wall
        out["producer_write_us_per_msg"] = put / len(plain) * 1e6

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
    "daemon_cpu_share_pct": "%", "caller_tick_cpu_us": "us CPU",
    "writer_proc_cpu_us_per_tick": "us CPU",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the long flight")
    args = ap.parse_args()
    res = run(args.minutes)
    print("| flight log | value | unit |\n|---|---:|---|")
    for k, v in res.items():
        unit = _UNITS.get(k.removesuffix("_per_msg"), "")
        print(f"| {k} | {v:,.2f} | {unit} |" if isinstance(v, float) else f"| {k} | {v} | {unit} |")


if __name__ == "__main__":
    main()
