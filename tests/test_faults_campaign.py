"""The fault campaign's pure parts (bench/faults_cases.py, bench/faults_check.py) and one smoke run.

The expected-action table is checked against the documents it is derived from (the interlock
table, the supervisor's exit codes, the config's limits, the emulator's PX4 parameters), and the
invariant checkers on hand-built records: each invariant passes on a clean run and fails on the
one defect it exists for. The smoke test flies one real run of the harness (SIGTERM, antx,
lockstep: ~15 s on the loaded 2-core machine).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest

from antx_offboard.emulator.params import default_params
from antx_offboard.files import load_config
from antx_offboard.safety import ACTION_OF_KIND
from antx_offboard.supervisor import OUTCOME_EXIT
from bench import faults_cases as fc
from bench.faults_check import GcsRecord, LogDigest, RunRecord, check_run

S = 1_000_000_000   # ns per s


def _case(name: str) -> fc.Case:
    return next(c for c in fc.CASES if c.name == name)


# --------------------------------------------------------------------------- the table


def test_every_fault_of_the_issue_is_in_the_campaign():
    names = {c.name for c in fc.CASES}
    for n in ("loss 0 %", "loss 5 %", "loss 20 %", "loss 50 %", "delay 0 ms", "delay 20 ms", "delay 100 ms",
              "drop 0.5 s", "drop 2 s", "drop 5 s", "SIGTERM", "SIGKILL", "GCS mode switch POSCTL"):
        assert n in names
    assert {c.kind for c in fc.CASES} == set(fc.KINDS)
    assert all(c.expected_key in fc.EXPECTED for c in fc.CASES)


def test_expected_events_carry_the_interlock_tables_action():
    for exp in fc.EXPECTED.values():
        for kind, action in exp.events:
            assert ACTION_OF_KIND[kind].name.lower() == action, kind


def test_expected_exit_codes_are_the_supervisors():
    for outcome, code in OUTCOME_EXIT.items():
        assert fc.EXIT_OF_OUTCOME[str(outcome)] == code


def test_expected_constants_match_the_config_and_the_emulator():
    cfg = load_config()
    assert fc.TELEMETRY_TIMEOUT_S == cfg.safety.telemetry_timeout_s
    assert fc.FLUSH_INTERVAL_S == cfg.log.flush_interval_s
    assert fc.TICK_S == pytest.approx(1.0 / cfg.controller.rate_hz)
    px4 = {p.name: p.value for p in default_params(0.4)}
    assert fc.COM_OF_LOSS_T_S == px4["COM_OF_LOSS_T"]
    assert px4["COM_OBL_RC_ACT"] == 0            # -> Position (FAILSAFE_MODE)
    # battery: 100 % at start, ~0.1 %/s at hover (900 s endurance): after ~20 s of flight a sag
    # of 75 points leaves 23-25 % (warn: between land and warn), 92 points 6-8 % (below land)
    for sag, lo, hi in ((75, cfg.safety.battery_land_pct, cfg.safety.battery_warn_pct),
                        (92, 0.0, cfg.safety.battery_land_pct)):
        left = (100.0 - 20 * 100.0 / 900.0 - sag, 100.0 - sag)
        assert lo < left[0] and left[1] < hi, sag


def test_campaign_selection():
    full = fc.campaign()
    assert len(full) == 2 * len(fc.CASES)
    quick = fc.campaign(quick=True)
    assert {v for _c, v in quick} == {"antx"} and {c.kind for c, _v in quick} == set(fc.KINDS)
    assert {c.kind for c, _v in fc.campaign(only=("drop",))} == {"drop"}
    with pytest.raises(ValueError, match="unknown fault kind"):
        fc.campaign(only=("flood",))
    # lockstep would hide a link drop and the hand-back race under loss: real time
    assert all(c.clock == "realtime" for c in fc.CASES if c.kind in ("drop", "loss"))


# --------------------------------------------------------------------------- synthetic runs


def _gcs(modes: list[tuple[float, str]], end_s: float = 30.0, status: dict[str, int] | None = None,
         texts: list[tuple[float, int, str]] = ()) -> GcsRecord:
    """Vehicle time = wall seconds - 100 (real time); heartbeats at 20 Hz from the mode list."""
    g = GcsRecord()
    g.samples = [(int((100 + 0.02 * i) * S), 0.02 * i) for i in range(int(end_s / 0.02) + 1)]
    status = status or {}
    t = 0.0
    while t <= end_s:
        mode = [m for t0, m in modes if t0 <= t][-1]
        g.heartbeats.append((int((100 + t) * S), mode, True, status.get(mode, 4)))
        t += 0.05
    g.texts = [(int((100 + ts) * S), comp, text) for ts, comp, text in texts]
    return g


def _log(events=(), mode_cmds=(), last_sp_s=20.0, counters=None, summary=True, last_s=25.0) -> LogDigest:
    return LogDigest(True, topics=frozenset({"/safety/event"}),
                     events=[(int((100 + t) * S), k, a) for t, k, a in events],
                     mode_cmds=[(int((100 + t) * S), m) for t, m in mode_cmds], setpoints=5000,
                     last_setpoint_ns=int((100 + last_sp_s) * S), has_summary=summary,
                     link=counters or {"rx_dropped": 0, "rx_bad_crc": 0}, link_messages=20,
                     last_ns=int((100 + last_s) * S))


def _summary(outcome: str, events=()) -> dict:
    return {"outcome": outcome, "safety_events": [{"time_s": 0.0, "kind": k, "action": a} for k, a in events]}


def _clean() -> RunRecord:
    case = _case("delay 0 ms")
    return RunRecord(case, "antx", 0, summary=_summary("completed"),
                     log=_log(mode_cmds=[(2.0, "OFFBOARD"), (20.0, "AUTO.LOITER")]),
                     gcs=_gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD"), (20.05, "AUTO.LOITER")]))


def test_a_clean_run_has_no_violations():
    r = check_run(_clean())
    assert r.violations == [] and r.outcome == "completed" and r.vehicle_exit == "handback"


def test_crash_hang_and_exit_code_are_violations():
    rec = _clean()
    rec.stderr = "Traceback (most recent call last):\n  ...\nKeyError: 'x'\n"
    assert any(v.startswith("crash") for v in check_run(rec).violations)
    assert any("hang" in v for v in check_run(replace(_clean(), hung=True)).violations)
    assert any("not a documented" in v for v in check_run(replace(_clean(), exit_code=-11)).violations)
    assert any("exit code 1 for outcome completed" in v for v in check_run(replace(_clean(), exit_code=1)).violations)
    assert any("left running" in v for v in check_run(replace(_clean(), leftover_pids=[4242])).violations)


def test_outcome_must_be_the_documented_one_and_match_its_events():
    rec = replace(_clean(), case=_case("drop 2 s"), onset_sim_s=15.0)
    v = check_run(rec).violations
    assert any("outcome completed is not the documented reaction" in x for x in v)
    assert any("no stale_telemetry->handback" in x for x in v)
    held = replace(_clean(), summary=_summary("completed", [("speed_soft", "hold")]))
    assert any("carry a hold" in x for x in check_run(held).violations)


def test_drop_reaction_is_timed_and_bounded():
    ev = [(15.31, "stale_telemetry", "handback")]
    rec = RunRecord(_case("drop 2 s"), "antx", 1, summary=_summary("link_lost", [("stale_telemetry", "handback")]),
                    log=_log(ev, [(2.0, "OFFBOARD"), (15.31, "AUTO.LOITER"), (17.3, "AUTO.LOITER")], last_sp_s=15.31),
                    gcs=_gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD"), (17.35, "AUTO.LOITER")]), onset_sim_s=15.0)
    r = check_run(rec)
    assert r.violations == [] and r.reaction_s == pytest.approx(0.31, abs=1e-6)
    slow = replace(rec, log=_log([(15.9, "stale_telemetry", "handback")], [(2.0, "OFFBOARD")], last_sp_s=15.9))
    assert any("reaction 0.900 s outside" in v for v in check_run(slow).violations)


def test_failsafe_is_allowed_only_when_the_daemon_was_cut_off_or_killed():
    fs = [(16.0, 1, "Failsafe activated")]
    gcs = _gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD"), (16.0, "POSCTL"), (17.35, "AUTO.LOITER")],
               status={"POSCTL": 5}, texts=fs)
    ev = [(15.31, "stale_telemetry", "handback")]
    drop = RunRecord(_case("drop 2 s"), "antx", 1, summary=_summary("link_lost", [("stale_telemetry", "handback")]),
                     log=_log(ev, [(2.0, "OFFBOARD"), (15.31, "AUTO.LOITER")], last_sp_s=15.31), gcs=gcs,
                     onset_sim_s=15.0)
    r = check_run(drop)
    assert r.violations == [] and r.vehicle_exit == "failsafe"
    # the same failsafe on a lossy (not cut) link: the daemon stopped streaming while it worked
    loss = replace(drop, case=_case("loss 20 %"), summary=_summary("completed"), onset_sim_s=None,
                   log=_log([], [(2.0, "OFFBOARD"), (15.0, "AUTO.LOITER")], last_sp_s=15.0,
                            counters={"rx_dropped": 40}))
    assert any("failsafe took the vehicle" in v for v in check_run(loss).violations)
    # a setpoint after the drop window: not cut off either
    late = replace(drop, log=_log(ev, [(2.0, "OFFBOARD")], last_sp_s=17.2))
    assert any("failsafe took the vehicle" in v for v in check_run(late).violations)


def test_link_lost_is_the_documented_reaction_to_a_real_silence_under_any_fault():
    # loss 50 %: a 0.36 s silence of all telemetry (a stall of the loaded machine) -> stale
    ev = [(15.36, "stale_telemetry", "handback")]
    rec = RunRecord(_case("loss 50 %"), "antx", 1, summary=_summary("link_lost", [("stale_telemetry", "handback")]),
                    log=replace(_log(ev, [(2.0, "OFFBOARD"), (15.36, "AUTO.LOITER")], last_sp_s=15.36,
                                     counters={"rx_dropped": 900}), stale_gap_s=0.36),
                    gcs=_gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD"), (15.4, "AUTO.LOITER")]))
    assert check_run(rec).violations == []
    # a stale_telemetry event after telemetry that was not silent that long is not in order
    short = replace(rec, log=replace(rec.log, stale_gap_s=0.1))
    v = check_run(short).violations
    assert any("silence of only 0.100 s" in x for x in v) and any("not the documented" in x for x in v)


def test_a_flight_ended_before_the_fault_keeps_only_the_faults_independent_invariants():
    # a soft limit aborted the sweep 1 s before the drop's onset; the hand-back went out 0.4 s
    # before the link went silent and only got through after it: the failsafe fired in the drop
    ev = [(14.0, "tilt_soft", "hold"), (14.6, "escalate", "handback")]
    gcs = _gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD"), (15.6, "POSCTL"), (17.1, "AUTO.LOITER")],
               status={"POSCTL": 5}, texts=[(15.6, 1, "Failsafe activated")])
    rec = RunRecord(_case("drop 2 s"), "antx", 1, summary=_summary("aborted", [(k, a) for _t, k, a in ev]),
                    log=_log(ev, [(2.0, "OFFBOARD"), (14.6, "AUTO.LOITER")], last_sp_s=14.6), gcs=gcs,
                    onset_sim_s=15.0)
    r = check_run(rec)
    assert r.violations == [] and r.outcome == "aborted before fault" and r.vehicle_exit == "failsafe"
    # the same failsafe with the link silent only from 1.5 s after the last setpoint: the
    # offboard-loss time-out ran out while the link worked
    late = replace(rec, onset_sim_s=16.2)
    assert any("failsafe took the vehicle" in v for v in check_run(late).violations)


def test_left_in_offboard_is_a_violation():
    rec = replace(_clean(), gcs=_gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD")]))
    assert any("still in OFFBOARD" in v for v in check_run(rec).violations)


def test_operator_mode_switch_no_mode_command_after_it():
    ev = [(15.6, "mode_change", "stop")]
    rec = RunRecord(_case("GCS mode switch POSCTL"), "antx", 1, summary=_summary("override", [("mode_change", "stop")]),
                    log=_log(ev, [(2.0, "OFFBOARD")], last_sp_s=15.6),
                    gcs=_gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD"), (15.0, "POSCTL")]), onset_sim_s=15.0)
    r = check_run(rec)
    assert r.violations == [] and r.vehicle_exit == "operator" and r.reaction_s == pytest.approx(0.6)
    fought = replace(rec, log=_log(ev, [(2.0, "OFFBOARD"), (15.7, "AUTO.LOITER")], last_sp_s=15.6))
    assert any("DO_SET_MODE" in v for v in check_run(fought).violations)


def test_sigkill_failsafe_and_log_up_to_the_kill():
    gcs = _gcs([(0.0, "AUTO.LOITER"), (2.0, "OFFBOARD"), (16.0, "POSCTL")], status={"POSCTL": 5},
               texts=[(16.0, 1, "Failsafe activated")])
    rec = RunRecord(_case("SIGKILL"), "antx", -9, log=_log(summary=False, last_s=14.8, last_sp_s=15.0), gcs=gcs,
                    onset_ns=int(115.0 * S))
    r = check_run(rec)
    assert r.violations == [] and r.outcome == "killed" and r.reaction_s == pytest.approx(1.0)
    early = replace(rec, log=_log(summary=False, last_s=12.0, last_sp_s=12.0))
    assert any("log ends" in v for v in check_run(early).violations)
    assert any("exit code 0 after SIGKILL" in v for v in check_run(replace(rec, exit_code=0)).violations)


def test_log_must_be_readable_and_record_the_fault():
    unreadable = replace(_clean(), log=LogDigest(False, error="not MCAP"))
    assert any("unreadable" in v for v in check_run(unreadable).violations)
    loss = replace(_clean(), case=_case("loss 5 %"))
    assert any("rx_dropped is 0" in v for v in check_run(loss).violations)
    open_log = replace(_clean(), log=replace(_clean().log, has_summary=False, truncated=True))
    v = check_run(open_log).violations
    assert any("no /flight/summary" in x for x in v) and any("truncated" in x for x in v)


def test_wall_to_vehicle_time_mapping():
    g = GcsRecord(samples=[(10 * S, 1.0), (11 * S, 4.0)])     # lockstep: 3 vehicle s per wall s
    assert g.sim_at(int(10.5 * S)) == pytest.approx(2.5)
    assert g.sim_at(12 * S) == pytest.approx(5.0)            # beyond: 1 s/s
    assert g.sim_at(9 * S) == pytest.approx(0.0)
    assert g.wall_at(2.0) == 11 * S and g.wall_at(9.0) is None


# --------------------------------------------------------------------------- one real run


@pytest.mark.timeout(120)
def test_smoke_sigterm_on_antx_in_lockstep(tmp_path):
    # the real harness: emulator + daemon over UDP, a ground station, SIGTERM mid-excitation
    from bench.faults_run import run_case

    r = check_run(run_case(_case("SIGTERM"), "antx", tmp_path))
    assert r.violations == [], r.violations
    assert r.outcome == "interrupted" and r.vehicle_exit == "handback"


# --------------------------------------------------------------------------- the bug it found


def _frames(data: bytes):
    """The MAVLink 2 frames of a datagram: (frame bytes, msgid, payload)."""
    i = 0
    while i + 12 <= len(data) and data[i] == 0xFD:
        n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        frame = data[i:i + n]
        yield frame, int.from_bytes(frame[7:10], "little"), frame[10:10 + data[i + 1]]
        i += n


class _Relay:
    """A UDP relay between the emulator's offboard link and the daemon that removes the frames
    ``eat(direction, msgid, payload)`` says (direction "down": to the daemon, "up": to the vehicle)."""

    def __init__(self, daemon_port: int, eat, after=None) -> None:
        import socket
        import threading

        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.daemon_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.daemon_side.bind(("127.0.0.1", 0))
        self.port = self.vehicle_side.getsockname()[1]
        self.daemon = ("127.0.0.1", daemon_port)
        self.vehicle: tuple[str, int] | None = None
        self.eat = eat
        self.after = after          # (direction, datagram) -> an extra datagram to send, or None
        self.eaten = 0
        self.injected = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _strip(self, data: bytes, direction: str) -> bytes:
        out = bytearray()
        for frame, msgid, payload in _frames(data):
            if self.eat(direction, msgid, payload.ljust(33, b"\0")):
                self.eaten += 1
            else:
                out += frame
        return bytes(out)

    def _run(self) -> None:
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(self.vehicle_side, selectors.EVENT_READ)
        sel.register(self.daemon_side, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(0.1):
                try:
                    data, addr = key.fileobj.recvfrom(65536)
                    if key.fileobj is self.vehicle_side:
                        self.vehicle = addr
                        data = self._strip(data, "down")
                        if data:
                            self.daemon_side.sendto(data, self.daemon)
                            extra = self.after("down", data) if self.after else None
                            if extra:
                                self.injected += 1
                                self.daemon_side.sendto(extra, self.daemon)
                    elif self.vehicle is not None:
                        data = self._strip(data, "up")
                        if data:
                            self.vehicle_side.sendto(data, self.vehicle)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.vehicle_side.close()
        self.daemon_side.close()


def _short_doublet(directory: Path) -> str:
    from e2e import short_doublet

    return short_doublet(directory)


def _fly_through(relay_eat, tmp_path, *args: str, experiment: str = "doublet_u", gcs: bool = False,
                 after=None, stats: dict | None = None, fly_args: tuple[str, ...] = ()):
    """``fly --connect`` through a :class:`_Relay` to an emulator; (process, summary, relay, ground station)."""
    import json
    import subprocess

    from e2e import ENV, EmulatorProcess, free_udp_port

    from bench.faults_run import GroundStation

    daemon_port, gcs_port = free_udp_port(), free_udp_port()
    relay = _Relay(daemon_port, relay_eat, after)
    station = GroundStation(gcs_port, Path(experiment).stem)
    emu = EmulatorProcess(relay.port, gcs_port, args).start()
    station.start(emu.gcs_bind_port)
    try:
        p = subprocess.run([sys.executable, "-m", "antx_offboard", "fly", "--experiment", experiment,
                            "--connect", f"udpin://127.0.0.1:{daemon_port}", "--takeoff", "--no-land",
                            *(("--lockstep",) if "--lockstep" in args else ()), *fly_args, "--json", "--log-dir",
                            str(tmp_path)], capture_output=True, text=True, timeout=150, env=ENV,
                           stdin=subprocess.DEVNULL, check=False)
        if not gcs:
            return p, json.loads(p.stdout), relay, station
        # the vehicle after the daemon: a second of its HEARTBEATs
        import time
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            time.sleep(0.05)
        return p, json.loads(p.stdout), relay, station
    finally:
        station.stop()
        emu.stop()
        if stats is not None:        # the emulator's exit line: its counters
            try:
                while (line := emu.read_json(5.0)).get("event") != "stats":
                    pass
                stats.update(line)
            except Exception:  # noqa: BLE001, S110 - the assertion below says what is missing
                pass
        emu.close()
        relay.close()


@pytest.mark.timeout(180)
def test_arming_with_every_ack_lost_flies_on_the_armed_heartbeat(tmp_path):
    # GIVEN a vehicle whose arming ACKs never reach the daemon (it does arm), what 20 % loss
    # did to one campaign run (4 ACKs lost in a row)
    def eat(direction, msgid, payload):
        return direction == "down" and msgid == 77 and int.from_bytes(payload[0:2], "little") == 400

    # WHEN the daemon takes off (ACK time-out 0.25 s: the four tries take 1 s, not 4)
    cfg = tmp_path / "fast_acks.yaml"
    cfg.write_text("link:\n  command_timeout_s: 0.25\n")
    p, s, relay, _gcs = _fly_through(eat, tmp_path, "--lockstep", experiment=_short_doublet(tmp_path),
                                     fly_args=("--config", str(cfg)))
    # THEN the armed HEARTBEAT is taken for the missing ACK and the experiment is flown
    # (before: "COMPONENT_ARM_DISARM (400): no COMMAND_ACK after 4 tries", outcome error)
    assert relay.eaten >= 4
    assert p.returncode == 0 and s["outcome"] == "completed", (s.get("error"), p.stderr[-1500:])


@pytest.mark.timeout(180)
def test_a_lost_handback_request_is_resent_before_px4s_offboard_loss_failsafe(tmp_path):
    # GIVEN a link that loses the first hand-back request (DO_SET_MODE AUTO.LOITER), in real time
    import struct

    first = {"done": False}

    def eat(direction, msgid, payload):
        if direction != "up" or msgid != 76 or first["done"]:
            return False
        _p1, p2, p3 = struct.unpack_from("<3f", payload, 0)
        cmd = int.from_bytes(payload[28:30], "little")
        if cmd == 176 and p2 == 4.0 and p3 == 3.0:
            first["done"] = True
            return True
        return False

    p, s, relay, gcs = _fly_through(eat, tmp_path, experiment=_short_doublet(tmp_path), gcs=True)
    # THEN the resent request hands back before PX4's COM_OF_LOSS_T (1 s) failsafe could act
    assert relay.eaten == 1 and s["outcome"] == "completed", (s, p.stderr[-1500:])
    texts = [t for _t, comp, t in gcs.rec.texts if comp == 1]
    assert not any("Failsafe" in t for t in texts), texts
    assert gcs.rec.heartbeats[-1][1] == "AUTO.LOITER"


@pytest.mark.timeout(180)
def test_a_garbage_datagram_after_a_sample_does_not_stall_the_lockstep_tick(tmp_path):
    # GIVEN garbage (a datagram that decodes to nothing) right behind every 20th ATTITUDE
    # datagram: the daemon defers that sample's tick for the queued datagram, which brings no
    # message (what 10 % corruption did to the sih_quadx campaign run: 99 stalls of 1 s)
    count = {"n": 0}

    def after(direction, data):
        if not any(msgid == 30 for _f, msgid, _p in _frames(data)):
            return None
        count["n"] += 1
        return b"\xfd\x09garbage-not-a-frame" if count["n"] % 20 == 0 else None

    stats: dict = {}
    p, s, relay, _gcs = _fly_through(lambda *a: False, tmp_path, "--lockstep", experiment=_short_doublet(tmp_path),
                                     after=after, stats=stats)
    assert p.returncode == 0 and s["outcome"] == "completed", (s, p.stderr[-1500:])
    # THEN the emulator never waited out its 1 s lockstep time-out for an answer once flying
    # (start-up has a few: nobody streams yet; before the fix one per injected datagram)
    assert relay.injected >= 20
    assert stats["lockstep"]["timeouts"] <= 3, (stats["lockstep"], relay.injected)
