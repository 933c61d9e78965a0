"""A synthetic but realistic flight written with FlightLog (no daemon needed).

A longitudinal quadratic sweep on the pitch-rate injection (rates output stage) at 250 Hz:
settle 3 s, excite 12 s, recover 4 s, done; a soft tilt WARN event at 10 s; telemetry
(attitude, local position), reference, controller, command and excitation every tick; status at
10 Hz; loop/link statistics at 1 Hz; raw MAVLink frames both ways every tick; the flight summary
at the end. Deterministic (seeded), so a child process and the test generate the same stream.

Imported by tests/test_flightlog*.py and tests/test_log_cli*.py (not a conftest); also used by
bench/bench_flightlog.py. Run as a script it is the child of the kill -9 tests:

    python tests/flightlog_fixtures.py child PATH timer|flushes|batch
"""

from __future__ import annotations

import atexit
import math
import shutil
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
from scipy.signal import chirp

from antx_offboard.config import LogConfig
from antx_offboard.flightlog.schemas import JSON_SCHEMA_DIALECT, SCHEMAS
from antx_offboard.flightlog.writer import FlightLog

T0_NS = 1_765_627_000_000_000_000  # 2025-12-13T11:56:40Z: log (receive) time of tick 0
START = datetime.fromtimestamp(T0_NS / 1e9, tz=UTC)
BOOT_NS = 5_000_000_000  # vehicle time at tick 0
RATE_HZ = 250.0
SETTLE_S, EXCITE_S, RECOVER_S = 3.0, 12.0, 4.0
EXPERIMENT = "long_sweep"
EVENT_T_S = 10.0
INJ_AMPLITUDE = 0.35  # rad/s on the pitch-rate setpoint
G = 9.80665

Event = tuple[str, str, Any, int, int]  # ("msg"|"raw", topic|direction, msg|bytes, log, publish)


def _frame(seq: int, msgid: int, payload: bytes) -> bytes:
    hdr = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, 1, 1,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    return hdr + payload + bytes([0x12, 0x34])


def phase_of(t: float, total: float) -> str:
    if t < SETTLE_S:
        return "settle"
    if t < SETTLE_S + EXCITE_S:
        return "excite"
    if t < min(total, SETTLE_S + EXCITE_S + RECOVER_S):
        return "recover"
    return "done"


def flight_events(seconds: float = SETTLE_S + EXCITE_S + RECOVER_S + 1.0, rate_hz: float = RATE_HZ,
                  seed: int = 7, raw: bool = True) -> Iterator[Event]:
    """The write stream of a synthetic flight, in write order."""
    rng = np.random.default_rng(seed)
    n = round(seconds * rate_hz)
    dt = 1.0 / rate_hz
    dt_ns = round(1e9 / rate_hz)
    jitter = rng.integers(0, 200_000, size=n)
    noise = rng.normal(0.0, 1.0, size=(n, 6))
    te = np.arange(n) * dt - SETTLE_S
    sweep = INJ_AMPLITUDE * chirp(np.clip(te, 0, EXCITE_S), f0=0.2, t1=EXCITE_S, f1=5.0,
                                  method="quadratic")
    # plant state: longitudinal u, q, theta + small lateral/directional/vertical motion
    u = q = th = 0.0
    yaw = 0.3
    thrust_trim = 0.4129
    battery = 95.0
    integ_pitch = 0.0
    phase_prev = ""
    events: list[dict[str, Any]] = []
    for k in range(n):
        t = k * dt
        tick_ns = T0_NS + k * dt_ns + int(jitter[k])
        rx_ns = tick_ns - 300_000
        pub_ns = BOOT_NS + k * dt_ns
        phase = phase_of(t, seconds)
        inj = float(sweep[k]) if phase == "excite" else 0.0
        # controller (a PI holding theta at the u-loop command) and a PX4-like rate loop
        u_ref = 0.0
        theta_cmd = -0.08 * (u_ref - u)
        theta_f = theta_cmd
        integ_pitch += (theta_f - th) * dt
        q_ctrl = 4.0 * (theta_f - th) + 0.5 * integ_pitch
        q_sp = q_ctrl + inj
        q += (q_sp - q) * dt / 0.04
        th += q * dt
        u += (-0.3 * u - G * th) * dt
        p = 0.01 * noise[k, 0]
        r = 0.005 * noise[k, 1]
        roll = 0.002 * noise[k, 2]
        w = 0.02 * noise[k, 3]
        yaw += r * dt
        battery -= 0.0004
        q_meas = q + 0.002 * noise[k, 4]
        th_meas = th + 0.0005 * noise[k, 5]

        if raw:
            yield ("raw", "rx", _frame(k, 30, bytes(28)), rx_ns - 50_000, pub_ns)
        yield ("msg", "/vehicle/attitude", {
            "t_s": t, "roll_rad": roll, "pitch_rad": th_meas, "yaw_rad": yaw,
            "p_rad_s": p, "q_rad_s": q_meas, "r_rad_s": r}, rx_ns, pub_ns)
        cy, sy = math.cos(yaw), math.sin(yaw)
        yield ("msg", "/vehicle/local_position", {
            "t_s": t, "x_m": 0.01 * k * dt, "y_m": 0.0, "z_m": -2.5 + 0.001 * noise[k, 0],
            "vx_m_s": u * cy, "vy_m_s": u * sy, "vz_m_s": w,
            "u_m_s": u, "v_m_s": 0.0, "w_m_s": w}, rx_ns, pub_ns)
        if k == 0:
            yield ("msg", "/vehicle/params", {
                "t_s": t, "params": {"MPC_THR_HOVER": 0.41, "MC_ROLLRATE_P": 0.15}},
                rx_ns, pub_ns)
        if k % 25 == 0:
            yield ("msg", "/vehicle/actuator_outputs", {
                "t_s": t, "time_usec": int(t * 1e6), "active": 4, "outputs": [0.41, 0.41, 0.41, 0.41]},
                rx_ns, pub_ns)
            yield ("msg", "/vehicle/status", {
                "t_s": t, "armed": True, "custom_mode": 6 << 16, "mode": "OFFBOARD",
                "system_status": 4, "battery_pct": round(battery, 3), "landed_state": 2},
                tick_ns, pub_ns)
        if phase != phase_prev:
            yield ("msg", "/experiment/phase", {
                "t_s": t, "experiment": EXPERIMENT, "phase": phase, "elapsed_s": t}, tick_ns, pub_ns)
            phase_prev = phase
        yield ("msg", "/reference", {
            "t_s": t, "u_m_s": u_ref, "v_m_s": 0.0, "w_m_s": 0.0, "yaw_rad": 0.3,
            "roll_rad": 0.0, "pitch_rad": theta_cmd, "u_f_m_s": u_ref, "v_f_m_s": 0.0,
            "w_f_m_s": 0.0, "roll_f_rad": 0.0, "pitch_f_rad": theta_f, "yaw_f_rad": 0.3},
            tick_ns, pub_ns)
        yield ("msg", "/controller", {
            "t_s": t, "nu_roll": -roll * 4.0, "nu_pitch": q_ctrl, "nu_yaw": -r, "nu_w": -w,
            "integrators": {"roll": 0.0, "pitch": integ_pitch, "yaw": 0.0, "w": 0.01, "u": 0.0,
                            "v": 0.0},
            "saturated": {"roll": False, "pitch": abs(q_sp) > 0.5, "yaw": False, "thrust": False,
                          "tilt": False, "rates": False},
            "roll_cmd_rad": 0.0, "pitch_cmd_rad": theta_cmd, "yaw_rate_cmd_rad_s": -r},
            tick_ns, pub_ns)
        yield ("msg", "/command", {
            "t_s": t, "output": "rates", "roll": -roll * 4.0, "pitch": q_sp, "yaw": -r,
            "thrust": thrust_trim - 0.5 * w, "injection_roll": 0.0, "injection_pitch": inj,
            "injection_yaw": 0.0, "injection_thrust": 0.0}, tick_ns, pub_ns)
        if phase == "excite":
            yield ("msg", "/excitation", {"t_s": t, "channel": "pitch", "value": inj,
                                          "phase": phase}, tick_ns, pub_ns)
        if raw:
            yield ("raw", "tx", _frame(k, 82, bytes(39)), tick_ns + 20_000, pub_ns)
        if k == int(EVENT_T_S * rate_hz):
            ev = {"t_s": t, "kind": "tilt_soft", "action": "WARN", "value": 0.55, "limit": 0.52,
                  "message": "tilt 31.5 deg > soft 30.0 deg"}
            events.append({"time_s": t, "kind": ev["kind"], "action": ev["action"]})
            yield ("msg", "/safety/event", ev, tick_ns, pub_ns)
        if k % int(rate_hz) == int(rate_hz) - 1:
            yield ("msg", "/stats/loop", {
                "t_s": t, "rate_hz": 249.98, "period_jitter_ms_p99": 0.21,
                "deadline_miss_pct": 0.0, "latency_ms_p50": 0.41, "latency_ms_p99": 0.93,
                "overruns": 0, "ticks": k + 1}, tick_ns, pub_ns)
            yield ("msg", "/stats/link", {
                "t_s": t, "rx_msgs": 3 * (k + 1), "tx_msgs": k + 2, "rx_bad_crc": 0,
                "rx_dropped": 1, "rx_out_of_order": 0, "rx_rate_hz": 750.0}, tick_ns, pub_ns)
    end_ns = T0_NS + n * dt_ns
    yield ("msg", "/flight/summary", {
        "experiment": EXPERIMENT, "outcome": "completed", "duration_s": n * dt,
        "log": "synthetic.mcap",
        "tracking": {},
        "loop": {"rate_hz": 249.98, "deadline_miss_pct": 0.0, "latency_ms_p50": 0.41,
                 "latency_ms_p99": 0.93},
        "safety_events": events}, end_ns, BOOT_NS + n * dt_ns)


METADATA = {
    "config": "controller:\n  output: rates\n  rate_hz: 250\n",
    "model": "name: antx\n",
    "version": {"antx_offboard": "0.1.0", "python": sys.version.split()[0]},
    "command_line": "antx-offboard fly --experiment long_sweep",
    "experiment": {"name": EXPERIMENT, "axis": "longitudinal", "kind": "sweep",
                   "channel": "pitch", "injection": "output"},
    "vehicle": {"sysid": "1", "autopilot": "PX4 (synthetic)", "hover_thrust": "0.4129"},
}


# --------------------------------------------------------------------------- schema validation

assert JSON_SCHEMA_DIALECT == jsonschema.Draft202012Validator.META_SCHEMA["$schema"]

#: Draft 2020-12 as the logs use it: ``null`` is a ``number`` (the writer's encoding of NaN/Inf,
#: which JSON lacks), and a tuple is an ``array`` (messages built in Python before encoding)
_CHECKER = jsonschema.Draft202012Validator.TYPE_CHECKER.redefine_many({
    "number": lambda c, v: v is None or jsonschema.Draft202012Validator.TYPE_CHECKER.is_type(
        v, "number"),
    "array": lambda c, v: isinstance(v, (list, tuple)),
})
LogValidator = jsonschema.validators.extend(jsonschema.Draft202012Validator, type_checker=_CHECKER)
_VALIDATORS: dict[str, Any] = {}


#: the keywords the logged schemas use. With these, whether a message is valid depends only on
#: its shape (``_shape``: keys, JSON types, integral floats, string values), so messages of one
#: shape are validated once. A schema with another keyword (``minimum``...) fails this check:
#: then the shape must carry what that keyword reads.
SHAPE_KEYWORDS = frozenset({"$schema", "$id", "title", "description", "type", "properties",
                            "additionalProperties", "required", "items", "enum", "contentEncoding"})
_PROBLEMS: dict[tuple[str, Any], list[str]] = {}


def _keywords(schema: Any) -> set[str]:
    if isinstance(schema, list):
        return set().union(*map(_keywords, schema))
    if not isinstance(schema, dict):
        return set()
    out = set(schema) - {"properties"}
    for k, v in schema.items():
        out |= set().union(*map(_keywords, v.values())) if k == "properties" else _keywords(v)
    return out


def _shape(v: Any) -> Any:
    if isinstance(v, dict):
        return ("object", tuple((k, _shape(x)) for k, x in v.items()))
    if isinstance(v, (list, tuple)):
        return ("array", tuple(map(_shape, v)))
    if isinstance(v, str):
        return ("string", v)
    if isinstance(v, float):          # 2.0 is a JSON integer, 2.5 is not
        return ("float", v.is_integer())
    return (type(v).__name__,)        # bool, int, None


def schema_problems(topic: str, msg: Any) -> list[str]:
    """``msg`` checked against the topic's logged JSON schema with jsonschema (Draft 2020-12,
    as the schemas declare): one ``<path>: <problem>`` line per error; empty: valid. Once per
    message shape (SHAPE_KEYWORDS): a flight's ~36,000 messages have a few dozen, and
    jsonschema takes ~100 us a message."""
    if topic not in SCHEMAS:
        return [f"unknown topic {topic!r}"]
    v = _VALIDATORS.get(topic)
    if v is None:
        schema = SCHEMAS[topic].schema
        LogValidator.check_schema(schema)
        assert _keywords(schema) <= SHAPE_KEYWORDS, (topic, _keywords(schema) - SHAPE_KEYWORDS)
        v = _VALIDATORS[topic] = LogValidator(schema)
    key = (topic, _shape(msg))
    found = _PROBLEMS.get(key)
    if found is None:
        found = _PROBLEMS[key] = [f"{e.json_path}: {e.message}" for e in
                                  sorted(v.iter_errors(msg), key=lambda e: list(map(str, e.absolute_path)))]
    return list(found)


@dataclass
class Flight:
    path: Path
    events: list[Event]
    stats: Any

    def expected(self, topic: str) -> list[tuple[int, int, Any]]:
        """(log_ns, publish_ns, message) written on ``topic`` (raw: "/mavlink/rx"...)."""
        out = []
        for kind, name, msg, lt, pt in self.events:
            t = f"/mavlink/{name}" if kind == "raw" else name
            if t == topic:
                out.append((lt, pt, msg))
        return out


def write_events(log: FlightLog, events) -> int:
    n = 0
    for kind, name, msg, lt, pt in events:
        if kind == "raw":
            log.write_raw(name, msg, lt, pt)
        else:
            log.write(name, msg, lt, pt)
        n += 1
    return n


def write_flight(path: Path, seconds: float = SETTLE_S + EXCITE_S + RECOVER_S + 1.0,
                 config: LogConfig | None = None, raw: bool = True) -> Flight:
    events = list(flight_events(seconds, raw=raw))
    cfg = config or LogConfig(queue_size=max(100_000, len(events) + 10))
    with FlightLog(path, METADATA, cfg, start_time=START) as log:
        write_events(log, events)
    return Flight(Path(path), events, log.stats())


_cache: dict[str, Flight] = {}


def cached_flight() -> Flight:
    """The 20 s synthetic flight, written once per test process into a temporary directory."""
    f = _cache.get("flight")
    if f is None:
        d = Path(tempfile.mkdtemp(prefix="antx-flightlog-"))
        atexit.register(shutil.rmtree, d, True)
        f = _cache["flight"] = write_flight(d / "20251213T115640Z_long_sweep.mcap")
    return f


# --------------------------------------------------------------------------- kill -9 child


def _child(path: str, mode: str) -> None:
    """Write the synthetic stream; report progress on stdout; wait to be killed."""
    events = list(flight_events(12.0))
    cfg = LogConfig(flush_interval_s=0.05, queue_size=1_000_000)
    log = FlightLog(path, METADATA, cfg, start_time=START)
    out = sys.stdout
    if mode == "timer":
        # write 8 s of flight, then idle: only the periodic flush puts it on disk
        n = write_events(log, events[: len(events) * 2 // 3])
        print(f"wrote {n}", file=out, flush=True)
        sys.stdin.read()  # block until killed
    elif mode == "flushes":
        # write in blocks, each followed by an explicit flush, forever (loop over the stream)
        i, block = 0, 2000
        while True:
            chunk = events[i:i + block]
            if not chunk:
                break
            write_events(log, chunk)
            i += len(chunk)
            log.flush(10.0)
            print(f"flushed {i}", file=out, flush=True)
        sys.stdin.read()
    elif mode == "batch":
        # the daemon's hand-off: one commit per tick (a tick starts with its received datagram);
        # then a tick written but not committed when the kill comes
        log.batch()
        cut = len(events) * 2 // 3
        while events[cut][0] != "raw" or events[cut][1] != "rx":
            cut += 1
        for i, (kind, name, msg, lt, pt) in enumerate(events[:cut]):
            if kind == "raw" and name == "rx" and i:
                log.commit()
            write_events(log, [(kind, name, msg, lt, pt)])
        log.commit()
        # every committed tick into the pipe (and on disk) before the uncommitted one: a
        # producer that goes idle leaves what a full pipe held back in its own queue (the
        # daemon's next tick sends it; this child has no next tick, and a SIGKILL loses it)
        assert log.flush(10.0)
        write_events(log, events[cut:cut + 5])
        print(f"wrote {cut}", file=out, flush=True)
        sys.stdin.read()
    raise SystemExit(0)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "child":
        _child(sys.argv[2], sys.argv[3])
    else:
        print(__doc__)
