"""Bit-exact regression of the control tick for the per-tick performance work (issue 15).

tests/data/tick_bits.npz was recorded by ``python -m tests.test_tick_perf_bits --write`` from
main's code before any of the issue-15 work on control/, safety/, supervisor/, experiments/ (at
1a3a929). It holds frozen inputs and, per tick, a SHA-256 of every output bit (floats through
``struct.pack('<d')``, everything else through ``repr``). It is the code's own output on
purpose: the performance work must not change one bit of what the tick computes, so this test
pins behaviour across it, it does not say the numbers are right (the other control, safety and
supervisor tests do that against independent references). Regenerate only for an intended
change of behaviour, and say so in the commit.

Two parts:

* ``step``: ``Controller.step`` (and ``BaselineController.step``) on the inputs of
  tests/data/control_golden.npz (its cases: limits clipped, dt jittered and clamped, yaw across
  +-pi, a non-finite tick), plus the closed-loop u/yaw doublet flight of bench/bench_control.py
  for both output stages: per tick the new state, the command, the status, ``finite`` and
  ``fault``; per case also the bumpless transfer of test_control_golden.
* ``chain``: the daemon's pure tick (runtime/daemon.py ``Daemon._tick`` without its I/O):
  ``SafetyInput``, ``Supervisor.step`` (interlocks, latch, sequencer), the law the decision
  names (takeover bumpless as the daemon does it), ``guard_sample``, ``Supervisor.observe``
  (with the hold law after a trip), on vehicle states recorded flying shortened experiments
  closed loop on the sim Plant: an output sweep in both stages, a reference doublet, a soft
  abort with a second soft event in HOLD, and a loss-of-control trip. Per tick every field
  of the decision (events included), of the law's output and state, of the guard sample and
  of the observe decision, and the guard's peaks.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import math
import random
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from antx_offboard.config import Config, ControllerConfig
from antx_offboard.control import (
    BaselineController,
    Controller,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
)
from antx_offboard.experiments import Sequencer
from antx_offboard.files import load_experiment, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.safety import SafetyInput, apply_overrides
from antx_offboard.sim import NoiseParams, Plant, measure
from antx_offboard.state import VehicleState
from antx_offboard.supervisor import Inputs, Law, PolicyConfig, Supervisor, guard_sample
from antx_offboard.vocab import Px4Mode

DATA = Path(__file__).parent / "data" / "tick_bits.npz"
_VEHICLE_FIELDS = tuple(f.name for f in dataclasses.fields(VehicleState))
BENCH_TICKS = 2000


# --------------------------------------------------------------------------- bits


def _bits(obj, out: list[bytes]) -> None:
    """Every bit of ``obj``: floats as IEEE doubles, records field by field, the rest by repr."""
    if obj is None or isinstance(obj, (bool, str, enum.Enum)):
        out.append(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, float):
        out.append(b"f" + struct.pack("<d", obj))
    elif isinstance(obj, int):
        out.append(f"i:{obj!r};".encode())
    elif isinstance(obj, (tuple, list)):
        out.append(f"{type(obj).__name__}[{len(obj)}".encode())
        for x in obj:
            _bits(x, out)
        out.append(b"]")
    elif isinstance(obj, dict):
        out.append(f"dict[{len(obj)}".encode())
        for k, v in obj.items():    # insertion order is part of the record
            _bits(k, out)
            _bits(v, out)
        out.append(b"]")
    elif dataclasses.is_dataclass(obj):
        out.append(f"{type(obj).__name__}(".encode())
        for f in dataclasses.fields(obj):
            out.append(f.name.encode() + b"=")
            _bits(getattr(obj, f.name), out)
        out.append(b")")
    else:
        raise TypeError(f"no bits for {type(obj).__name__}")


def digest(*objs) -> bytes:
    parts: list[bytes] = []
    for o in objs:
        _bits(o, parts)
    return hashlib.sha256(b"".join(parts)).digest()[:16]


def _vehicle(row) -> VehicleState:
    return VehicleState(*(float(x) for x in row))


def _vrow(vs: VehicleState) -> list[float]:
    return [getattr(vs, n) for n in _VEHICLE_FIELDS]


# --------------------------------------------------------------------------- step


def _golden_module():
    from tests import test_control_golden as g
    return g


def step_case_digests(case: str, rec: dict[str, np.ndarray]) -> np.ndarray:
    """Per tick digest of the law of test_control_golden's ``case`` fed its recorded inputs."""
    g = _golden_module()
    law = g._law(case)
    h = rec[f"{case}/hold"]
    hold, dt = HoldPoint(*(float(x) for x in h[:4])), float(h[4])
    st = law.initial_state(_vehicle(rec[f"{case}/initial_vehicle"]), hold)
    rows = [digest(st)]
    for k, row in enumerate(rec[f"{case}/vehicle"]):
        st, out = g._replay_tick(law, st, _vehicle(row), k, dt, hold)
        rows.append(digest(st, out.command, out.status, out.finite, out.fault))
    if isinstance(law, Controller):
        vs = _vehicle(rec[f"{case}/transfer_vehicle"])
        base = BaselineController(ControllerConfig(), law.hover_thrust)
        thold = HoldPoint(vs.x_m + 0.3, vs.y_m - 0.2, vs.z_m + 0.1, vs.yaw_rad - 0.1)
        bst = base.initial_state(vs, thold)
        for _ in range(5):
            bst, bout = base.step(bst, vs, g._ref(100), Injection(), 0.004, thold, False)
        for ex in (False, True):
            t_st = law.initial_state_from(vs, thold, bout.command, g._ref(100), excite=ex)
            rows.append(digest(t_st, law.reset_integrators(t_st)))
    return np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(-1, 16)


def _bench_ref(k: int, dt: float) -> tuple[Reference, bool]:
    """bench/bench_control.py ``_record``'s reference and excite flag at tick ``k``."""
    t = k * dt
    a = 0.5 if 1.0 <= t < 4.0 else (-0.5 if 4.0 <= t < 7.0 else 0.0)
    return Reference(u_m_s=a, yaw_offset_rad=math.radians(30.0) * a * 2.0), 1.0 <= t < 7.0


def bench_flight(stage: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """bench_control's closed-loop doublet flight: (hold + initial vehicle, vehicles, dt)."""
    model = load_model(default_model_path())
    pl = Plant(model)
    pl.set_hover(10.0)
    c = Controller(ControllerConfig(), model, model.hover_thrust, output=stage)
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    st = c.initial_state(vs, hold)
    rng = random.Random(1)
    dt = pl.params.dt_s
    rows = []
    for k in range(BENCH_TICKS):
        ref, excite = _bench_ref(k, dt)
        vs = measure(pl.vehicle_state(), rng, NoiseParams())
        rows.append(_vrow(vs))
        st, out = c.step(st, vs, ref, Injection(), dt, hold, excite)
        cmd = out.command
        if stage == "torque":
            pl.step_torque(cmd.roll, cmd.pitch, cmd.yaw, cmd.thrust)
        else:
            pl.step_rates(cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s, cmd.thrust)
    head = [hold.x_m, hold.y_m, hold.z_m, hold.yaw_rad, dt]
    return np.array(head), np.array(rows), np.array(rows[0])


def bench_digests(stage: str, head: np.ndarray, vehicles: np.ndarray) -> np.ndarray:
    model = load_model(default_model_path())
    c = Controller(ControllerConfig(), model, model.hover_thrust, output=stage)
    hold, dt = HoldPoint(*(float(x) for x in head[:4])), float(head[4])
    vss = [_vehicle(r) for r in vehicles]
    st = c.initial_state(vss[0], hold)
    rows = [digest(st)]
    for k, vs in enumerate(vss):
        ref, excite = _bench_ref(k, dt)
        st, out = c.step(st, vs, ref, Injection(), dt, hold, excite)
        rows.append(digest(st, out.command, out.status, out.finite, out.fault))
    return np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(-1, 16)


# --------------------------------------------------------------------------- chain


def _experiment(name: str):
    exp = load_experiment(name)
    if name == "long_sweep":   # 1 s settle, a 4 s sweep 0.5-15 Hz, 1 s recover
        sig = dataclasses.replace(exp.signal, duration_s=4.0, fade_in_s=1.0, fade_out_s=0.5)
        return dataclasses.replace(exp, signal=sig, settle_s=1.0, recover_s=1.0)
    if name == "doublet_u":    # 0.5 s settle, 1 s each way, 1 s recover
        sig = dataclasses.replace(exp.signal, pulse_s=1.0)
        return dataclasses.replace(exp, signal=sig, settle_s=0.5, recover_s=1.0)
    raise ValueError(name)


#: case -> (experiment, output stage, ticks, settle override [s] or None)
CHAIN_CASES = {
    "sweep-rates": ("long_sweep", "rates", 1560, None),
    "sweep-torque": ("long_sweep", "torque", 1560, None),
    "doublet-rates": ("doublet_u", "rates", 960, None),
    "soft-abort-rates": ("long_sweep", "rates", 1150, None),
    "guard-trip-rates": ("long_sweep", "rates", 560, 3.0),
}


def _perturb(case: str, k: int, vs: VehicleState, dt: float) -> VehicleState:
    """What the chain sees of the measured state (the recorded inputs are after this)."""
    if case == "soft-abort-rates" and 500 <= k < 505:
        return dataclasses.replace(vs, roll_rad=vs.roll_rad + 0.42)   # tilt > 20 deg: soft
    if case == "soft-abort-rates" and 1000 <= k < 1004:
        return dataclasses.replace(vs, vx_m_s=vs.vx_m_s + 2.5)        # speed > 2 m/s: soft
    if case == "guard-trip-rates" and 300 <= k < 450:
        w = 2.0 * math.pi * 3.0
        t = (k - 300) * dt
        return dataclasses.replace(vs, roll_rad=vs.roll_rad + 0.15 * math.sin(w * t),
                                   p_rad_s=vs.p_rad_s + 0.15 * w * math.cos(w * t))
    return vs


class Chain:
    """The daemon's tick without I/O (runtime/daemon.py ``Daemon._tick``, ``_takeover``)."""

    def __init__(self, case: str) -> None:
        name, stage, _, settle = CHAIN_CASES[case]
        cfg = Config()
        model = load_model(default_model_path())
        exp = _experiment(name)
        if settle is not None:
            exp = dataclasses.replace(exp, settle_s=settle)
        self.laws = {
            Law.NDI: Controller(cfg.controller, model, model.hover_thrust, output=stage),
            Law.BASELINE: BaselineController(cfg.controller, model.hover_thrust),
        }
        self.dt = 1.0 / cfg.controller.rate_hz
        self.sup = Supervisor(
            PolicyConfig(law="ndi", hold_s=max(exp.recover_s, 3.0),
                         reference_experiment=exp.injection == "reference"),
            Sequencer(exp, stage), apply_overrides(cfg.safety, exp.limits), cfg.guard,
            cfg.controller.rate_hz, base_limits=cfg.safety)
        self.sup.set_hold(HoldPoint(0.0, 0.0, -10.0, 0.0))
        self.limits = cfg.controller.limits
        self.state = None
        self.last_cmd = None
        self.finite = True
        self.offboard = int(Px4Mode.OFFBOARD)

    def _takeover(self, law, vs, hold):
        ctl = self.laws[law]
        last = self.last_cmd
        if law == Law.NDI and isinstance(last, RatesCommand):
            return ctl.initial_state_from(vs, hold, last)
        return ctl.initial_state(vs, hold, thrust=last.thrust if last is not None else None)

    def tick(self, i: int, vs: VehicleState) -> tuple[object, bytes]:
        """The command sent (None: nothing) and the digest of everything the tick computed."""
        now = 10.0 + i * self.dt
        o = self.offboard
        rec: list = []
        d = self.sup.step(now, Inputs(
            SafetyInput(now, vs, 0.0, 0.0, 0.0, 0.0, 0.0, None, True, o, None, o, True), self.finite))
        rec.append(d)
        cmd = None
        if d.law is not None and d.law is not Law.IDLE:
            law = self.laws[d.law]
            if d.takeover:
                self.state = self._takeover(d.law, vs, d.hold)
            self.state, out = law.step(self.state, vs, d.ref, d.inj, self.dt, d.hold, d.excite)
            rec += [self.state, out]
            if not out.finite:
                self.finite = False
                rec.append(self.sup.step(now, Inputs(
                    SafetyInput(now, vs, 0.0, 0.0, 0.0, 0.0, 0.0, None, True, o, None, o, True),
                    finite=False)))
            else:
                sample = guard_sample(now, vs, out, self.limits)
                trip = self.sup.observe(now, sample)
                rec += [sample, trip]
                if trip is not None and trip.law is not None:
                    law = self.laws[trip.law]
                    self.state = self._takeover(trip.law, vs, trip.hold)
                    self.state, out = law.step(self.state, vs, trip.ref, trip.inj, self.dt,
                                               trip.hold, False)
                    rec += [self.state, out]
                if trip is None or trip.law is not None:
                    cmd = out.command
                    self.last_cmd = cmd
        if d.handback or d.stop:
            self.sup.released()
        rec += [self.sup.guard.peaks, self.sup.phase, self.sup.law, self.sup.outcome]
        return cmd, digest(*rec)


def chain_flight(case: str) -> tuple[np.ndarray, list[str]]:
    """Fly ``case`` closed loop on the sim Plant: the vehicle states the chain saw, and the
    kinds of the supervisor's events."""
    _, stage, n, _ = CHAIN_CASES[case]
    ch = Chain(case)
    pl = Plant(load_model(default_model_path()))
    pl.set_hover(10.0)
    rng = random.Random(3)
    rows = []
    sent = None     # nothing sent: the vehicle flies on with the last setpoint (a test plant)
    for i in range(n):
        vs = _perturb(case, i, measure(pl.vehicle_state(), rng, NoiseParams()), ch.dt)
        rows.append(_vrow(vs))
        cmd, _ = ch.tick(i, vs)
        sent = cmd if cmd is not None else sent
        if sent is None:
            raise RuntimeError(f"{case}: nothing sent at tick {i}")
        if isinstance(sent, RatesCommand):
            pl.step_rates(sent.roll_rate_rad_s, sent.pitch_rate_rad_s, sent.yaw_rate_rad_s, sent.thrust)
        else:
            pl.step_torque(sent.roll, sent.pitch, sent.yaw, sent.thrust)
    return np.array(rows), [e.kind for e in ch.sup.events]


def chain_digests(case: str, vehicles: np.ndarray) -> np.ndarray:
    ch = Chain(case)
    rows = [ch.tick(i, _vehicle(r))[1] for i, r in enumerate(vehicles)]
    return np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(-1, 16)


# --------------------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def bits():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


def _first_difference(now: np.ndarray, rec: np.ndarray) -> str:
    if now.shape != rec.shape:
        return f"shape {now.shape} vs recorded {rec.shape}"
    bad = np.nonzero(np.any(now != rec, axis=1))[0]
    return f"{len(bad)} rows differ, first at row {bad[0]}" if len(bad) else ""


@pytest.mark.parametrize("case", _golden_module().CASES)
def test_step_bits_on_the_control_golden_inputs(bits, case):
    g = _golden_module()
    with np.load(g.DATA) as z:
        rec = {k: z[k] for k in z.files if k.startswith(case + "/")}
    diff = _first_difference(step_case_digests(case, rec), bits[f"step/{case}"])
    assert not diff, f"{case}: {diff}"


@pytest.mark.parametrize("stage", ["rates", "torque"])
def test_step_bits_on_the_bench_doublet_flight(bits, stage):
    now = bench_digests(stage, bits[f"bench/{stage}/head"], bits[f"bench/{stage}/vehicle"])
    diff = _first_difference(now, bits[f"bench/{stage}/digest"])
    assert not diff, f"bench {stage}: {diff}"


@pytest.mark.parametrize("case", list(CHAIN_CASES))
def test_tick_chain_bits(bits, case):
    now = chain_digests(case, bits[f"chain/{case}/vehicle"])
    diff = _first_difference(now, bits[f"chain/{case}/digest"])
    assert not diff, f"chain {case}: {diff}"


def test_the_chain_flights_exercise_the_policy(bits):
    """The recording is worth something only if the branches were taken."""
    kinds = {case: set(str(bits[f"chain/{case}/events"]).split(",")) for case in CHAIN_CASES}
    assert {"takeover", "flight_over"} <= kinds["sweep-rates"]
    assert {"takeover", "flight_over"} <= kinds["sweep-torque"]
    assert {"takeover", "flight_over"} <= kinds["doublet-rates"]
    assert {"tilt_soft", "hold", "speed_soft", "escalate"} <= kinds["soft-abort-rates"]
    assert "loss_of_control" in kinds["guard-trip-rates"]


def test_digest_sees_one_bit() -> None:
    a = Reference(0.1, 0.0, 0.0, 0.0)
    b = Reference(math.nextafter(0.1, 1.0), 0.0, 0.0, 0.0)
    assert digest(a) != digest(b)
    assert digest(0.0) != digest(-0.0)
    assert digest(1.0) != digest(1)


def _write() -> None:
    g = _golden_module()
    out: dict[str, np.ndarray] = {}
    with np.load(g.DATA) as z:
        rec = {k: z[k] for k in z.files}
    for case in g.CASES:
        out[f"step/{case}"] = step_case_digests(case, rec)
    for stage in ("rates", "torque"):
        head, vehicles, _ = bench_flight(stage)
        out[f"bench/{stage}/head"] = head
        out[f"bench/{stage}/vehicle"] = vehicles
        out[f"bench/{stage}/digest"] = bench_digests(stage, head, vehicles)
    for case in CHAIN_CASES:
        vehicles, kinds = chain_flight(case)
        out[f"chain/{case}/vehicle"] = vehicles
        out[f"chain/{case}/digest"] = chain_digests(case, vehicles)
        out[f"chain/{case}/events"] = np.array(",".join(kinds))
        print(case, kinds)
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **out)
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")


if __name__ == "__main__":
    if "--write" in sys.argv:
        _write()
