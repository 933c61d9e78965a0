"""End-to-end: the real `antx-offboard fly` daemon against the real emulator, separate processes
over UDP on free ports. Lockstep where timing would make a test flaky; real time where the
test is about timing.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import pytest
from e2e import (
    ENV,
    UDP_STAGE,
    EmulatorProcess,
    Gcs,
    LineReader,
    check_catalogue_flight,
    fly_cmd,
    free_udp_port,
    read_log,
    run_fly,
    short_doublet,
)

from antx_offboard.cli import main
from antx_offboard.files import load_config, load_experiment, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.supervisor import Outcome
from antx_offboard.supervisor.inprocess import fly_in_process

DOUBLETS = ("doublet_u", "doublet_v", "doublet_w", "yaw_doublet")


@pytest.mark.parametrize("experiment", [
    pytest.param("doublet_u", marks=pytest.mark.xdist_group("doublet_u_flight")),
    *DOUBLETS[1:]])
def test_catalogue_doublet_completes_in_lockstep(request, tmp_path: Path, experiment: str):
    # each catalogue experiment is flown once over UDP, in one stage (e2e.UDP_STAGE; the sweeps
    # and PRBS: tests/test_ident_flights.py); the other stage in process (the next test).
    # Every flight lands and checks the disarm: after the hand-back PX4 flies, nobody is
    # waited for and the bundled emulator's clock runs at runtime.lockstep_free_run_speed (x10),
    # 0.6 s of wall time for the landing (doublet_u: conftest's doublet_u_flight, whose log
    # tests/test_log_cli_e2e.py reads too)
    output = UDP_STAGE[experiment]
    if experiment == "doublet_u":
        r = request.getfixturevalue("doublet_u_flight")
    else:
        r = run_fly("--experiment", experiment, "--lockstep", "--output", output, log_dir=tmp_path)
    assert r.returncode == 0, (r.summary, r.stderr[-2000:])
    check_catalogue_flight(r.summary, experiment, output, landed=True)


def test_lockstep_answers_the_held_frame_when_the_stream_starts(tmp_path: Path):
    # GIVEN a lockstep emulator that holds t = 0 up to 60 s for the controller's set-up, and a
    # daemon whose watchdog (runtime.lockstep_timeout_s) is 60 s too
    ours, gcs_port = free_udp_port(), free_udp_port()
    emu = EmulatorProcess(ours, gcs_port, ("--lockstep", "--start-hold", "60", "--seed", "3")).start()
    cfg = tmp_path / "slow_watchdog.yaml"
    cfg.write_text("runtime:\n  lockstep_timeout_s: 60.0\n")
    try:
        # WHEN it flies a short doublet: the t = 0 frame went out before the daemon listened
        # (it asks for the samples it needs), the clock waits at the frame the daemon last
        # ticked (its set-up's), and no fresh sample comes before the daemon answers it
        p = subprocess.run(fly_cmd("--experiment", short_doublet(tmp_path), "--connect", f"udpin://127.0.0.1:{ours}",
                                   "--takeoff", "--lockstep", "--no-land", "--config", str(cfg),
                                   "--log-dir", str(tmp_path), "--json"),
                           capture_output=True, text=True, timeout=45, env=ENV, stdin=subprocess.DEVNULL)
    finally:
        emu.close()
    # THEN the stream's first setpoint answered it at once: the flight is over well before
    # either 60 s wait could have ended (before: the set-up waited out the hold for its
    # telemetry, the first setpoint was the watchdog's tick, 60 s after the set-up's)
    assert p.returncode == 0, p.stderr[-2000:]
    assert json.loads(p.stdout)["outcome"] == "completed"


@pytest.fixture(scope="module")
def nominal():
    return load_config(), load_model(default_model_path())


@pytest.mark.parametrize("experiment", DOUBLETS)
def test_catalogue_doublet_in_the_other_stage_in_process(nominal, experiment: str):
    # the stage not flown over UDP: the daemon's supervisor and laws on the emulator's plant
    # (sensor noise, one-tick delay), no sockets; the sweeps' other stage (rates) is flown in
    # process by tests/test_not_antx.py (the whole catalogue, both stages, mismatch and wind)
    cfg, model = nominal
    output = "torque" if UDP_STAGE[experiment] == "rates" else "rates"
    r = fly_in_process(replace(cfg, controller=replace(cfg.controller, output=output)), model,
                       load_experiment(experiment))
    safety = [(e.kind, e.message) for e in r.events if e.kind not in ("takeover", "flight_over")]
    assert r.outcome == Outcome.COMPLETED and safety == [], safety
    (axis, m), = r.tracking.items()
    assert m["overshoot_pct"] < 10.0, (axis, m)
    assert m["rise_time_s"] is not None and m["rise_time_s"] < 2.0, (axis, m)


def _gcs_mode_switch_flight(tmp_path: Path, experiment: str, fly_args: tuple[str, ...] = ()):
    """Fly with an external emulator and a GCS; returns (emulator, gcs, fly process, stderr reader)."""
    ours, gcs_port = free_udp_port(), free_udp_port()
    emu = EmulatorProcess(ours, gcs_port, ("--lockstep", "--seed", "3")).start()
    gcs = Gcs(gcs_port, emu.gcs_bind_port)
    proc = subprocess.Popen(fly_cmd("--experiment", experiment, "--connect", f"udpin://127.0.0.1:{ours}",
                                    "--takeoff", "--lockstep",
                                    "--log-dir", str(tmp_path), "--json", *fly_args),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=ENV)
    return emu, gcs, proc


def test_operator_mode_switch_stops_commanding_within_one_tick(tmp_path: Path):
    # GIVEN a flight of doublet_u with a ground station attached on the GCS link
    emu, gcs, proc = _gcs_mode_switch_flight(tmp_path, "doublet_u", ("--land",))
    try:
        # WHEN the GCS sees the daemon's STATUSTEXT (forwarded) that the excitation started
        gcs.wait_statustext("doublet_u excite", 120.0)
        # AND switches the vehicle to POSCTL from the GCS link
        gcs.set_mode(3)
        out, err = proc.communicate(timeout=120)
    finally:
        gcs.close()
        emu.stop()
    summary = json.loads(out)
    # THEN the outcome is override, exit non-zero, and nothing more was commanded
    assert summary["outcome"] == "override", (summary, err[-2000:])
    assert proc.returncode != 0
    assert any(e["kind"] == "mode_change" and e["action"] == "stop" for e in summary["safety_events"])
    log = read_log(summary["log"])
    status = log["/vehicle/status"]
    t_switch = next(pub for _lt, pub, m in status if m["mode"] == "POSCTL")
    after = [pub for _lt, pub, _m in log["/command"] if pub > t_switch]
    assert len(after) <= 1, f"{len(after)} setpoints after the operator's mode change"
    # and the daemon never switched back: no OFFBOARD heartbeat after the switch, no landing
    assert not [m for _lt, pub, m in status if pub > t_switch and m["mode"] == "OFFBOARD"]
    # the HEARTBEATs recorded after the first POSCTL one (by log time: in lockstep the vehicle
    # clock stands still once nobody streams, and its repeated HEARTBEAT has the same stamp)
    i_switch = next(i for i, (_lt, _pub, m) in enumerate(status) if m["mode"] == "POSCTL")
    tx_modes = [m for _lt, _pub, m in status[i_switch + 1:]]
    assert tx_modes and all(m["mode"] == "POSCTL" for m in tx_modes), [(pub, m["mode"]) for _lt, pub, m in status[-6:]]


def test_link_loss_hands_back_on_stale_telemetry(tmp_path: Path):
    # the emulator's offboard link goes silent for 3 s once the experiment runs (sim time 14 s:
    # boot + take-off + settle is about 10 s); real time so the 0.3 s time-out is wall time
    r = run_fly("--experiment", "doublet_u", "--fault", "drop:14:3", "--no-land", log_dir=tmp_path, timeout_s=120)
    s = r.summary
    assert s["outcome"] == "link_lost", (s, r.stderr[-2000:])
    assert r.returncode != 0
    ev = [e for e in s["safety_events"] if e["kind"] == "stale_telemetry"]
    assert ev and ev[0]["action"] == "handback"
    log = read_log(s["log"])
    att = [pub for _lt, pub, _m in log["/vehicle/attitude"]]
    gaps = [b - a for a, b in zip(att, att[1:])]
    assert max(gaps) > 2.5e9  # the drop happened (vehicle time, ns)
    # the stale-telemetry event is logged after the last sample before the drop (how soon, in
    # wall time, is bench/bench_timing_checks.py's: a wall-clock figure, not asserted here)
    ev_log = log["/safety/event"][0]
    assert [lt for lt, _p, _m in log["/vehicle/attitude"] if lt < ev_log[0]]


def test_gust_soft_limit_aborts_the_excitation_and_holds(tmp_path: Path):
    # a 25 m/s 1-cosine gust during the excitation (X_u = -0.10/s makes it push ~2.5 m/s^2):
    # the doublets' speed soft limit (1.5 m/s) trips -> abort the excitation, hold
    r = run_fly("--experiment", "doublet_u", "--lockstep", "--fault", "gust:13:25:3", log_dir=tmp_path)
    s = r.summary
    assert s["outcome"] == "aborted", (s, r.stderr[-2000:])
    kinds = {(e["kind"], e["action"]) for e in s["safety_events"]}
    assert ("speed_soft", "hold") in kinds or ("tilt_soft", "hold") in kinds, kinds
    log = read_log(s["log"])
    phases = [m[2]["phase"] for m in log["/experiment/phase"]]
    assert "aborted" in phases
    # after the abort no excitation: the reference of the doublet axis is back to zero
    t_abort = next(pub for _lt, pub, m in log["/experiment/phase"] if m["phase"] == "aborted")
    exc_after = [m["value"] for _lt, pub, m in log["/excitation"] if pub > t_abort]
    assert all(v == 0.0 for v in exc_after)
    # it held under our controller (still commanding) after the abort before handing back
    assert [pub for _lt, pub, _m in log["/command"] if pub > t_abort]


def test_real_time_flight_with_ten_percent_packet_loss_completes_and_reports_its_loop(tmp_path: Path):
    # Real time (no lockstep) at 100 Hz, 10 % of the packets lost both ways: the flight
    # completes, the loss was real (sequence gaps seen), and the loop statistics are there and
    # consistent. How well the deadlines are met is a property of the machine, measured by
    # bench/bench_realtime.py, not asserted here.
    r = run_fly("--experiment", "doublet_v", "--rate", "100", "--fault", "loss:10", "--no-land",
                log_dir=tmp_path, timeout_s=120)
    s = r.summary
    assert s.get("outcome") == "completed", (s, r.stderr[-2000:])
    assert s["link"]["dropped"] > 0
    loop = s["loop"]
    assert loop["rate_hz"] > 0 and 0.0 <= loop["deadline_miss_pct"] <= 100.0
    assert 0 < loop["latency_ms_p50"] <= loop["latency_ms_p99"]
    assert loop["ticks"] > 100


def _start_fly(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, LineReader]:
    proc = subprocess.Popen(fly_cmd(*args, "--log-dir", str(tmp_path)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=ENV)
    return proc, LineReader(proc.stderr)


def test_sigint_mid_flight_hands_back_and_closes_a_valid_log(tmp_path: Path):
    proc, err = _start_fly(tmp_path, "--experiment", "long_sweep", "--lockstep", "--json")
    try:
        err.wait_for("long_sweep: excite", 120)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    s = json.loads(out)
    assert s["outcome"] == "interrupted" and proc.returncode == 130
    log = read_log(s["log"])  # the mcap reader reads it whole: summary and index written
    assert log["/flight/summary"][0][2]["outcome"] == "interrupted"
    modes = [m["mode"] for _lt, _p, m in log["/vehicle/status"]]
    assert "AUTO.LOITER" in modes[modes.index("OFFBOARD"):], "handed back to hold"


def test_kill_9_leaves_a_readable_log(tmp_path: Path):
    proc, err = _start_fly(tmp_path, "--experiment", "long_sweep", "--lockstep")
    line = err.wait_for("started bundled emulator (pid", 60)
    emu_pid = int(line.split("(pid ")[1].split(",")[0])
    try:
        err.wait_for("long_sweep: excite", 120)
        proc.kill()
        proc.wait(10)
        t_kill = time.time_ns()    # after it is gone: every time stamp it wrote is earlier
    finally:
        import os

        try:
            os.kill(emu_pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    (path,) = list(tmp_path.glob("*.mcap"))
    from mcap.records import Channel, Footer, Message
    from mcap.stream_reader import StreamReader

    from antx_offboard.flightlog.reader import open_log

    # the daemon's flight-log writer process sees end of file and completes the file
    deadline = time.monotonic() + 30
    while True:
        with open_log(path) as r:
            if r.complete:
                break
        assert time.monotonic() < deadline, "the killed flight's log was not completed"
        time.sleep(0.05)  # polling the condition (the writer process writes the file)
    topics: dict[str, int] = {}
    names: dict[int, str] = {}
    last = 0
    rec = None
    with open(path, "rb") as f:
        # the mcap library's stream reader reads it record by record, to the footer
        for rec in StreamReader(f).records:
            if isinstance(rec, Channel):
                names[rec.id] = rec.topic
            elif isinstance(rec, Message):
                topic = names[rec.channel_id]
                topics[topic] = topics.get(topic, 0) + 1
                last = max(last, rec.log_time)
    assert isinstance(rec, Footer)
    assert topics.get("/vehicle/attitude", 0) > 100 and topics.get("/command", 0) > 100, topics
    assert "/experiment/phase" in topics
    # data up to the kill: how close (flushed every second, wall time) is
    # bench/bench_timing_checks.py's
    assert 0 < last <= t_kill


@pytest.mark.parametrize(
    "args, needle",
    [
        (("--experiment", "doublet_u", "--connect", "udpin://0.0.0.0"), "--connect"),
        (("--experiment", "doublet_u", "--connect", "carrier-pigeon://x:1"), "carrier-pigeon"),
        (("--experiment", "long_swep"), "long_sweep"),
        (("--experiment", "doublet_u", "--config", "MISSING"), "MISSING"),
    ],
)
def test_bad_input_is_one_line_nonzero_and_nothing_is_sent(tmp_path: Path, capsys, args, needle):
    # in process (the CLI's main, as the console script calls it); the process exit code and
    # stderr of a bad config file: the next test
    assert main(["fly", *args, "--gcs-port", str(free_udp_port()), "--log-dir", str(tmp_path / "logs")]) != 0
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert needle in lines[0] or needle.lstrip("-") in lines[0], lines[0]
    assert not (tmp_path / "logs").exists(), "nothing opened, no log written"


def test_bad_config_field_is_named(tmp_path: Path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("safety:\n  tilt_soft_deg: steep\n")
    p = subprocess.run(fly_cmd("--experiment", "doublet_u", "--config", str(cfg)), capture_output=True,
                       text=True, timeout=60, env=ENV, stdin=subprocess.DEVNULL)
    assert p.returncode != 0 and p.stderr.count("\n") == 1
    assert f"{cfg}: safety.tilt_soft_deg:" in p.stderr
