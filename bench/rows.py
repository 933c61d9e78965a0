"""The rows: what each benchmark runs and measures (the table is in ``report.py``).

- closed loop over UDP against a fresh real-time emulator, for our daemon and the two MAVSDK
  clients (:func:`closed_loop_run`; measured by the wire tap, ``tap.py``);
- the control tick's pure chain (:func:`controller_step`), a ``long_sweep`` flown in lockstep
  and the log export of it (:func:`lockstep_long_sweep`), post-flight ``identify`` / ``analyze``
  (:func:`post_flight`), memory over a long real-time flight (:func:`long_flight`);
- the per-area ``bench/bench_*.py`` modules, each ``run() -> dict`` (:func:`module_row`).
"""

from __future__ import annotations

import bisect
import importlib
import inspect
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .emulator import BenchEmulator, free_port
from .procstats import Sampler, json_objects, log, stop_process, wait_quiet
from .tap import Capture, Tap, analyse, analyse_lockstep, pct, window_done

__all__ = ["call_run", "client_command", "closed_loop_run", "controller_step", "emulator_row", "flightlog_row",
           "grpc_python", "lockstep_long_sweep", "long_flight", "module_row", "post_flight", "run_sampled"]

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent


# ---------------------------------------------------------------------------------------------
# closed loop: one client against a fresh emulator


def run_sampled(cmd: list[str], timeout_s: float, every_s: float = 0.25,
                others: tuple[int, ...] = (),
                stop_when: Callable[[], bool] | None = None) -> tuple[subprocess.Popen, str, str, Sampler]:
    """Run ``cmd`` (in ROOT, its own session) to its end while a :class:`Sampler` polls it.

    Past ``timeout_s`` [s], or once ``stop_when()`` is true (polled every 0.1 s), it is stopped
    (SIGINT, then SIGKILL). Returns (process, stdout, stderr, sampler).
    """
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            cwd=ROOT, text=True, start_new_session=True)
    sampler = Sampler(proc.pid, every_s=every_s, others=others)
    t_end = time.monotonic() + timeout_s
    while True:
        try:
            out, err = proc.communicate(timeout=0.1 if stop_when is not None else timeout_s)
            break
        except subprocess.TimeoutExpired:    # communicate() may be called again: nothing is lost
            if time.monotonic() >= t_end or (stop_when is not None and stop_when()):
                stop_process(proc)
                out, err = proc.communicate()
                break
    sampler.stop()
    return proc, out, err, sampler


CLIMB_S = 3.0      # OFFBOARD time before the window (climb to the hover height)
LOCKSTEP_SKIP_S = 1.0   # in lockstep, vehicle s before the window (keeping up while climbing counts too)


def client_command(client: str, target_hz: float, duration_s: float, url: str, workdir: Path,
                   grpc_python: str | None, lockstep: bool = False) -> list[str]:
    """The command line of one closed-loop client (antx, floor, mavsdk, mavsdk_grpc)."""
    climb = CLIMB_S
    if client == "antx":
        exp = hover_experiment(workdir, settle_s=climb + duration_s + 1.0)
        return [sys.executable, "-m", "antx_offboard", "fly", "--connect", url, "--takeoff", "--no-land",
                "--rate", f"{target_hz:g}", "--experiment", str(exp), "--json", "--log-dir", str(workdir / "logs"),
                *(["--lockstep"] if lockstep else [])]
    if lockstep:
        raise ValueError(f"{client}: only our daemon is flown in lockstep")
    common = ["--connect", url, "--rate", f"{target_hz:g}", "--duration", f"{duration_s + 1.0:g}",
              "--climb", f"{climb:g}"]
    if client == "mavsdk":
        return [sys.executable, str(BENCH / "mavsdk_client.py"), *common]
    if client == "floor":
        return [sys.executable, str(BENCH / "pymavlink_floor.py"), *common]
    if client == "mavsdk_grpc":
        assert grpc_python is not None
        return [grpc_python, str(BENCH / "mavsdk_grpc_client.py"), *common]
    raise ValueError(client)


def hover_experiment(workdir: Path, settle_s: float) -> Path:
    """A hover-hold experiment of the wanted length (a tiny w doublet at the end)."""
    path = workdir / "bench_hover.yaml"
    path.write_text(
        "name: bench_hover\n"
        "description: benchmark hover hold (tiny w doublet at the end)\n"
        "axis: vertical\nchannel: w\ninjection: reference\ntrim: hover_hold\n"
        "signal:\n  type: doublet\n  pulse_s: 0.5\n"
        "amplitude: -0.05\n"
        f"settle_s: {settle_s:.1f}\nrecover_s: 1.0\n")
    return path


def closed_loop_run(client: str, target_hz: float, duration_s: float, grpc_python: str | None,
                    quiet_wait_s: float = 0.0, lockstep: bool = False) -> dict:
    """Fly one client at one target rate; the row at the emulator's port (module doc).

    ``lockstep``: the emulator in lockstep (our daemon only) and the figures in vehicle time
    (``tap.analyse_lockstep``: does the loop keep up); the window is then vehicle seconds.
    The client is stopped (SIGINT) once the window is over (``tap.window_done``).
    """
    phys = max(250.0, target_hz)
    if quiet_wait_s > 0 and not lockstep:
        wait_quiet(quiet_wait_s)
    with tempfile.TemporaryDirectory(prefix="antx-bench-") as td, BenchEmulator(phys, lockstep=lockstep) as emu:
        work = Path(td)
        tap = Tap(emu.port).start() if emu.port else None
        url = f"udpin://0.0.0.0:{emu.client_port}"
        cmd = client_command(client, target_hz, duration_s, url, work, grpc_python, lockstep)
        # our daemon's hover outlasts the window: stopped 0.5 s after it; the other clients end
        # on their own 1 s after it (their --duration), stopped only if they do not
        skip_s, margin_s = (LOCKSTEP_SKIP_S, 0.5) if lockstep else (CLIMB_S, 0.5 if client == "antx" else 3.0)
        stop_when = ((lambda: window_done(tap.cap, time.time_ns(), duration_s, skip_s, lockstep, margin_s))
                     if tap else None)
        t_start = time.time_ns()
        proc, out, err, sampler = run_sampled(cmd, duration_s + 90.0, every_s=0.05 if lockstep else 0.25,
                                              others=(emu.pid, os.getpid()), stop_when=stop_when)
        t_end = time.time_ns()
        cap = tap.stop() if tap else Capture()
    emu_lines = emu.lines()
    row: dict[str, Any] = {"target_hz": target_hz, "physics_hz": phys, "exit_code": proc.returncode}
    if lockstep:
        row["lockstep"] = True
    client_json = json_objects(out)
    if client == "antx":
        summary = client_json[-1] if client_json else {}
        row["daemon"] = {"outcome": summary.get("outcome"), "loop": summary.get("loop")}
    else:
        res = [m for m in client_json if m.get("event") in ("result", "error")]
        row["client"] = res[-1] if res else None
    emu_stats = [m for m in emu_lines if isinstance(m, dict) and m.get("event") == "stats"]
    if emu_stats:
        st = emu_stats[-1]
        off = (st.get("links") or {}).get("offboard") or {}
        row["emulator"] = {"overruns": st.get("overruns"), "rtf": st.get("rtf"), "setpoints": off.get("setpoints"),
                           "setpoints_rejected": off.get("setpoints_rejected"),
                           "cpu_pct": 100.0 * st["cpu_s"] / st["wall_s"] if st.get("cpu_s") and st.get("wall_s") else None,
                           "lockstep_timeouts": (st.get("lockstep") or {}).get("timeouts"),
                           }
    span = cap.offboard_span()
    if span is None:
        row.update(achieved_hz=0.0, deadline_miss_pct=100.0, latency_ms_p50=None, latency_ms_p99=None,
                   cpu_pct=None, error="never reached OFFBOARD: " + (err.strip().splitlines()[-1] if err.strip() else
                                                                    f"exit {proc.returncode}"))
        return row
    if lockstep:
        row.update(analyse_lockstep(cap, target_hz, duration_s, LOCKSTEP_SKIP_S))
        if "wall_s" not in row:
            return row
        t0, t1 = _lockstep_wall_window(cap, span, duration_s)
    else:
        t0 = span[0] + int(CLIMB_S * 1e9)
        t1 = min(span[1], t0 + int(duration_s * 1e9))
        row.update(analyse(cap, target_hz, t0, t1))
    row["cpu_pct"] = sampler.cpu_pct(t0, t1)
    if row.get("achieved_hz") and math.isfinite(row["cpu_pct"]):
        # CPU per setpoint; in lockstep per vehicle second of control: cpu [s/wall s] / (Hz * rtf)
        per_wall_hz = row["achieved_hz"] * (row.get("realtime_factor") or 1.0)
        row["cpu_ms_per_tick"] = 10.0 * row["cpu_pct"] / per_wall_hz
    row["background_cpu_pct"] = sampler.background_pct(t0, t1)
    row["rss_mb"] = max((s[2] for s in sampler.samples), default=math.nan)
    row["tap_cpu_pct"] = 100.0 * tap.cpu_s / ((t_end - t_start) * 1e-9) if tap else math.nan
    if not lockstep and row["window_s"] < 0.8 * duration_s:
        row["note"] = f"OFFBOARD window only {row['window_s']:.1f} s"
    if lockstep and row.get("sim_s", 0.0) < 0.8 * duration_s:
        row["note"] = f"OFFBOARD window only {row['sim_s']:.1f} vehicle s"
    return row


def _lockstep_wall_window(cap: Capture, span: tuple[int, int], duration_s: float) -> tuple[int, int]:
    """Wire times [ns] of the first and last ATTITUDE of ``analyse_lockstep``'s window."""
    i0 = bisect.bisect_left(cap.attitude, span[0])
    b_start = cap.attitude_boot_ms[i0] + LOCKSTEP_SKIP_S * 1e3
    b_stop = b_start + duration_s * 1e3
    ts = [t for t, b in zip(cap.attitude[i0:], cap.attitude_boot_ms[i0:], strict=False)
          if b_start <= b <= b_stop and t <= span[1]]
    return ts[0], ts[-1]


def grpc_python(log_failure: list) -> str | None:
    """bench/.venv-grpc/bin/python with mavsdk-grpc installed (created on first use), or None."""
    venv = BENCH / ".venv-grpc"
    py = venv / "bin" / "python"
    check = [str(py), "-c", ("import mavsdk_grpc, mavsdk_grpc.bin, os; "
             "d=os.path.dirname(mavsdk_grpc.bin.__file__); assert os.path.exists(os.path.join(d,'mavsdk_server'))")]
    if py.exists() and subprocess.run(check, check=False, capture_output=True).returncode == 0:
        return str(py)
    log("creating bench/.venv-grpc (python -m venv + pip install mavsdk-grpc) ...")
    try:
        base = getattr(sys, "_base_executable", sys.executable)
        subprocess.run([base, "-m", "venv", str(venv)], check=True, capture_output=True, text=True, timeout=300)
        (venv / ".gitignore").write_text("*\n")
        r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "mavsdk-grpc"],
                           check=False, capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            raise RuntimeError("pip install mavsdk-grpc failed: " + (r.stderr.strip().splitlines() or ["?"])[-1])
        if subprocess.run(check, check=False, capture_output=True).returncode != 0:
            raise RuntimeError("mavsdk-grpc installed but mavsdk_grpc / its mavsdk_server is missing")
    except Exception as e:  # noqa: BLE001 - recorded in the JSON and the table, never a crash
        log_failure.append(f"{type(e).__name__}: {e}")
        return None
    return str(py)


# ---------------------------------------------------------------------------------------------
# other rows


def _bench_module(name: str):
    try:
        return importlib.import_module(f"bench.{name}")
    except ModuleNotFoundError as e:
        if e.name in (f"bench.{name}",):
            return None
        raise


def _chain_stats(samples_ns: list[int]) -> dict:
    us = sorted(x / 1e3 for x in samples_ns)
    return {"p50": pct(us, 50), "p99": pct(us, 99), "max": us[-1]}


def _time_chain(stage: str, n: int, repeats: int) -> dict:
    """One control tick's pure chain as the daemon runs it: SafetyInput + evaluate + latch update,
    Sequencer.step (long_sweep: settle then the sweep), Controller.step. Inputs: the noisy
    closed-loop doublet flight recorded by bench/bench_control.py. Best repeat by p99."""
    import gc

    import bench.bench_control as bc
    from antx_offboard.config import SafetyLimits
    from antx_offboard.experiments import Sequencer
    from antx_offboard.files import load_experiment, load_model
    from antx_offboard.paths import default_model_path
    from antx_offboard.safety import Latch, SafetyInput, apply_overrides, evaluate
    from antx_offboard.vocab import Px4Mode

    model = load_model(default_model_path())
    c, st0, hold, ticks, dt = bc._record(model, stage)
    exp = load_experiment("long_sweep")
    limits = apply_overrides(SafetyLimits(), exp.limits)
    seq = Sequencer(exp, stage)
    step, m = c.step, len(ticks)
    runs, cpu_runs = [], []
    for rep in range(repeats + 2):            # the first is a warm-up, the last on the CPU clock
        clock = time.thread_time_ns if rep == repeats + 1 else time.perf_counter_ns
        st, sst, latch = st0, seq.start(0.0), Latch()
        samples = [0] * n
        gc.collect()
        for i in range(n):
            vs, _ref, _ex = ticks[i % m]
            now = i * dt
            t0 = clock()
            inp = SafetyInput(now_s=now, state=vs, attitude_age_s=0.002, position_age_s=0.002, engage_x_m=0.0,
                              engage_y_m=0.0, ground_z_m=0.0, battery_pct=90.0, engaged=True,
                              expected_mode=Px4Mode.OFFBOARD, pending_mode=None, vehicle_mode=Px4Mode.OFFBOARD, armed=True,
                              climbing=False, experiment_elapsed_s=now, experiment_total_s=exp.total_s)
            latch = latch.update(evaluate(inp, limits))
            tick = seq.step(sst, now)
            sst = tick.state
            st, _out = step(st, vs, tick.reference, tick.injection, dt, hold, tick.phase.name == "EXCITE")
            samples[i] = clock() - t0
        if rep == repeats + 1:
            cpu_runs.append(_chain_stats(samples))
        elif rep:
            runs.append(_chain_stats(samples))
    best = min(runs, key=lambda r: r["p99"])
    best["cpu_p50"], best["cpu_p99"] = cpu_runs[0]["p50"], cpu_runs[0]["p99"]
    return best


def call_run(mod: Any, **kwargs: Any) -> dict:
    """``mod.run(**kwargs)`` with only the keyword arguments its ``run`` takes (the per-area
    modules are owned by other areas and may change their options)."""
    params = inspect.signature(mod.run).parameters
    if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
        kwargs = {k: v for k, v in kwargs.items() if k in params}
    return mod.run(**kwargs)


def controller_step(n: int = 10000, repeats: int = 3, quick: bool = False) -> dict:
    """controller_step_us: {p50, p99} of the full pure tick chain (rates stage, the default) and
    per_stage {rates, torque}: that chain plus bench/bench_control.py's Controller.step alone.
    ``quick``: fewer calls (5000 x 3 repeats)."""
    mod = _bench_module("bench_control")
    if mod is None:
        return {"p50": None, "p99": None, "note": "bench/bench_control.py not present yet"}
    if quick:
        n, repeats = 5000, 3
    alone = call_run(mod, n=n, repeats=repeats) if quick else mod.run()
    out: dict[str, Any] = {"per_stage": {}, "load_avg_1min": alone.get("load_avg_1min")}
    for stage in ("rates", "torque"):
        row: dict[str, Any] = {}
        try:
            row.update(_time_chain(stage, n, repeats))
        except Exception as e:  # noqa: BLE001 - chain timing needs bench_control internals; keep controller-only
            row["chain_error"] = f"{type(e).__name__}: {e}"
        best = (alone.get(stage) or {}).get("best") or {}
        row["controller_only_p50"] = best.get("median_us")
        row["controller_only_p99"] = best.get("p99_us")
        if "p99" not in row:
            row["p50"], row["p99"] = row["controller_only_p50"], row["controller_only_p99"]
        out["per_stage"][stage] = row
    out["p50"] = out["per_stage"]["rates"]["p50"]
    out["p99"] = out["per_stage"]["rates"]["p99"]
    out["what"] = "safety evaluate + latch + sequencer step + controller step (one tick's pure chain)"
    out["calls"], out["repeats"] = n, repeats
    return out


def emulator_row(quick: bool = False) -> dict:
    """bench/bench_emulator.py's lockstep real-time factors; ``quick``: the 250/250 case only,
    10 simulated s."""
    mod = _bench_module("bench_emulator")
    if mod is None:
        return {"note": "bench/bench_emulator.py not present yet"}
    if not quick:
        return mod.run()
    return call_run(mod, sim_s=10.0, cases=((250.0, 250.0),))


def lockstep_long_sweep(exports: bool = True, log_dir: Path | None = None) -> dict:
    """``fly --experiment long_sweep --lockstep`` (bundled emulator) end to end: wall time,
    simulated time from the log, real-time factor; ``exports``: then time ``log export``.
    The log is written to ``log_dir`` (kept, for :func:`post_flight`) or a temporary one."""
    with tempfile.TemporaryDirectory(prefix="antx-bench-") as tmp:
        td = str(log_dir or tmp)
        t0 = time.monotonic()
        cmd = [sys.executable, "-m", "antx_offboard", "fly", "--experiment", "long_sweep", "--lockstep", "--json",
               "--log-dir", td, "--gcs-port", str(free_port())]
        p, out, err, sampler = run_sampled(cmd, 900.0, others=(os.getpid(),))
        wall = time.monotonic() - t0
        smp = sampler.samples
        objs = json_objects(out)
        summary: dict = objs[-1] if objs else {}
        logs = sorted(Path(td).glob("*.mcap"))
        size = logs[-1].stat().st_size if logs else 0
        sim_s = _log_vehicle_span_s(logs[-1]) if logs else math.nan
        res = {"wall_s": wall, "exit_code": p.returncode, "outcome": summary.get("outcome"),
               "flight_s": sim_s, "daemon_duration_s": summary.get("duration_s"), "log_mb": size / 1e6,
               "cpu_s_fly_and_emulator": (smp[-1][1] if smp else math.nan),
               "background_cpu_pct": sampler.background_pct(smp[0][0], smp[-1][0]) if smp else math.nan}
        if math.isfinite(sim_s):
            res["realtime_factor"] = sim_s / wall
            res["log_mb_per_sim_min"] = size / 1e6 / (sim_s / 60.0)
        if p.returncode != 0 and not summary:
            res["error"] = (err.strip().splitlines() or [f"exit {p.returncode}"])[-1]
        if logs:
            res["_log"] = str(logs[-1])
            if exports:
                res.update(export_times(logs[-1]))
        return res


def _log_vehicle_span_s(path: Path) -> float:
    """Simulated seconds covered by a flight log (publish_time = vehicle time of /vehicle/attitude)."""
    from mcap.reader import make_reader

    lo = hi = None
    with open(path, "rb") as f:
        for _schema, _channel, msg in make_reader(f).iter_messages(topics=["/vehicle/attitude"]):
            t = msg.publish_time
            lo = t if lo is None else min(lo, t)
            hi = t if hi is None else max(hi, t)
    return (hi - lo) * 1e-9 if lo is not None else math.nan


def export_times(log_path: Path) -> dict:
    out = {}
    for fmt in ("csv", "mat"):
        with tempfile.TemporaryDirectory(prefix="antx-bench-export-") as td:
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "antx_offboard", "log", "export", str(log_path),
                                "--format", fmt, "--out", td], check=False, capture_output=True, text=True, cwd=ROOT)
            if r.returncode == 0:
                out[f"export_{fmt}_s"] = time.monotonic() - t0
            else:
                out[f"export_{fmt}_error"] = (r.stderr.strip().splitlines() or [f"exit {r.returncode}"])[-1]
    return out


def long_flight(duration_s: float, rate_hz: float = 250.0, quiet_wait_s: float = 0.0) -> dict:
    """Our daemon in real time for ``duration_s`` of hover: RSS over the flight (no growth)."""
    if quiet_wait_s > 0:
        wait_quiet(quiet_wait_s)
    with (tempfile.TemporaryDirectory(prefix="antx-bench-") as td,
          BenchEmulator(max(250.0, rate_hz)) as emu):
        work = Path(td)
        url = f"udpin://0.0.0.0:{emu.client_port}"
        exp = hover_experiment(work, settle_s=max(1.0, duration_s - 2.0))
        cmd = [sys.executable, "-m", "antx_offboard", "fly", "--connect", url, "--takeoff", "--no-land",
               "--rate", f"{rate_hz:g}", "--experiment", str(exp), "--json", "--log-dir", str(work / "logs")]
        p, out, err, sampler = run_sampled(cmd, duration_s + 120.0, every_s=1.0)
        logs = sorted((work / "logs").glob("*.mcap"))
        size = logs[-1].stat().st_size if logs else 0
    s = sampler.samples
    objs = json_objects(out)
    summary = objs[-1] if objs else {}
    res: dict[str, Any] = {"duration_s": duration_s, "rate_hz": rate_hz, "exit_code": p.returncode,
                           "outcome": summary.get("outcome"), "loop": summary.get("loop"),
                           "log_mb": size / 1e6}
    if len(s) >= 4:
        rss = [x[2] for x in s]
        k = max(1, len(rss) // 10)
        res["rss_mb_start"] = sum(rss[k:2 * k]) / k          # after start-up, ~10 % into the run
        res["rss_mb_end"] = sum(rss[-k - 1:-1]) / k if len(rss) > k + 1 else rss[-1]
        res["rss_mb_max"] = max(rss)
        res["rss_growth_mb"] = res["rss_mb_end"] - res["rss_mb_start"]
        cpu = s[-2][1] - s[k][1]
        res["cpu_pct"] = 100.0 * cpu / ((s[-2][0] - s[k][0]) * 1e-9) if len(s) > k + 2 else math.nan
        if size and summary.get("duration_s"):
            res["log_mb_per_min"] = size / 1e6 / (summary["duration_s"] / 60.0)
    if p.returncode not in (0,) and not summary:
        res["error"] = (err.strip().splitlines() or [f"exit {p.returncode}"])[-1]
    return res


def post_flight(log_path: str | None) -> dict:
    cmds = ROOT / "antx_offboard" / "commands"
    out: dict[str, Any] = {}
    if not (cmds / "identify.py").exists():
        out["identify"] = {"note": "skipped: `antx-offboard identify` not present yet"}
    elif log_path:
        with tempfile.TemporaryDirectory() as td:
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "antx_offboard", "identify", log_path, "--out",
                                str(Path(td) / "m.yaml")], check=False, capture_output=True, text=True, cwd=ROOT)
            out["identify"] = {"wall_s": time.monotonic() - t0, "exit_code": r.returncode, "log": Path(log_path).name}
            if r.returncode:
                out["identify"]["error"] = (r.stderr.strip().splitlines() or ["?"])[-1]
    if not (cmds / "analyze.py").exists():
        out["analyze"] = {"note": "skipped: `antx-offboard analyze` not present yet"}
    else:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "antx_offboard", "analyze"], check=False, capture_output=True, text=True, cwd=ROOT)
        out["analyze"] = {"wall_s": time.monotonic() - t0, "exit_code": r.returncode}
        if r.returncode:
            out["analyze"]["error"] = (r.stderr.strip().splitlines() or ["?"])[-1]
    return out


def flightlog_row(minutes: float) -> dict:
    mod = _bench_module("bench_flightlog")
    if mod is None:
        return {"note": "bench/bench_flightlog.py not present yet"}
    return mod.run(minutes=minutes)


def module_row(name: str) -> dict:
    mod = _bench_module(name)
    if mod is None:
        return {"note": f"bench/{name}.py not present yet"}
    return mod.run()
