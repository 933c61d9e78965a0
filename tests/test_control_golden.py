"""Golden regression of the control laws: ``step`` reproduces recorded closed-loop flights.

The numbers in tests/data/control_golden.npz were recorded from the NDI and baseline laws as
they were before the NDI was rebuilt from stage functions (commit "tests: golden regression of
Controller.step"), by ``python -m tests.test_control_golden --write``. They are the code's own
output on purpose: this test pins behaviour across a refactor, it does not say the numbers are
right (the other control tests do that against independent references). Regenerate them only
for an intended change of the law, and say so in the commit.

Each case flies the sim Plant (or the quad-X plant) in process from trimmed hover: velocity and
yaw doublets that cross yaw +-pi, position hold on and off, injection bursts large enough to
clip the rate / torque limits, a jittered dt with ticks beyond the clamp and beyond the
second-order filters' sub-step threshold, and one non-finite input tick. Recorded per tick: the
measured vehicle state (the law's input), the command, every state field and every numeric
ControllerStatus field; per case also the bumpless transfer from the baseline
(``initial_state_from``, ``reset_integrators``). The test replays the recorded inputs open
loop: no plant, so a change in sim/ does not move these numbers, and no feedback to amplify
rounding.
"""

from __future__ import annotations

import math
import random
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from antx_offboard.config import ControllerConfig
from antx_offboard.control import (
    BaselineController,
    Controller,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
)
from antx_offboard.control.types import ControllerStatus
from antx_offboard.files import load_model
from antx_offboard.model import Parameter, RateLoopAxis, RateLoopModel
from antx_offboard.paths import default_model_path
from antx_offboard.sim import NoiseParams, Plant, measure
from antx_offboard.sim.quadx import QuadXParams, QuadXPlant
from antx_offboard.state import VehicleState

DATA = Path(__file__).parent / "data" / "control_golden.npz"
SIH_MODEL = default_model_path().parent / "sih_quadx.yaml"
TICKS = 300
#: |recorded - now| allowed, per value (relative to max(1, |recorded|))
TOL = 1e-9

CASES = (
    "antx-rates-inversion",
    "antx-rates-ideal",
    "antx-rates-auto",
    "antx-torque",
    "antx-no-rate-loop",
    "slow-rate-loop-inversion",
    "sih-rates-inversion",
    "antx-baseline",
)


def _with_rate_loop(model, tau, delay):
    ax = RateLoopAxis(Parameter(tau, "s", 10.0), Parameter(delay, "s", 10.0))
    return replace(model, rate_loop=RateLoopModel(ax, ax, ax))


def _setup(case: str):
    """(law, plant, stage) of a case."""
    antx = load_model(default_model_path())
    cfg = ControllerConfig()
    if case == "antx-baseline":
        pl = Plant(antx)
        return BaselineController(cfg, antx.hover_thrust), pl, "rates"
    if case == "sih-rates-inversion":
        sih = load_model(SIH_MODEL)
        pl = QuadXPlant(QuadXParams())
        return Controller(cfg, sih, QuadXParams().hover_thrust, output="rates",
                          rates_stage="inversion"), pl, "rates"
    model, stage, rstage = antx, "rates", "inversion"
    if case == "antx-rates-ideal":
        rstage = "ideal"
    elif case == "antx-rates-auto":
        rstage = "auto"
    elif case == "antx-torque":
        stage = "torque"
    elif case == "antx-no-rate-loop":
        model = replace(antx, rate_loop=None)
    elif case == "slow-rate-loop-inversion":
        model = _with_rate_loop(antx, 0.15, 0.03)  # sih-like: alpha 1 (rates_design)
    return Controller(cfg, model, antx.hover_thrust, output=stage, rates_stage=rstage), Plant(
        antx
    ), stage


def _ref(k: int) -> Reference:
    t = k * 0.004
    u = 0.6 if 0.2 <= t < 0.7 else (-0.6 if 0.7 <= t < 1.2 else 0.0)
    v = 0.4 if 0.5 <= t < 1.0 else 0.0
    w = -0.5 if 1.0 <= t < 1.3 else 0.0
    yaw = math.radians(40.0) if 0.3 <= t < 1.1 else 0.0  # from a 170 deg trim: crosses +-pi
    return Reference(u, v, w, yaw)


def _inj(k: int) -> Injection:
    if 120 <= k < 130:
        return Injection(roll=8.0, pitch=-0.05, yaw=0.02, thrust=0.05)  # clips the roll limit
    if 250 <= k < 256:
        return Injection(roll=-0.05, pitch=-9.0, yaw=-9.0, thrust=-0.9)  # clips pitch, yaw, T
    if 270 <= k < 280:
        return Injection(roll=0.1 * math.sin(k), pitch=0.1 * math.cos(k), yaw=0.05, thrust=0.02)
    return Injection()


def _dt(k: int, dt: float) -> float:
    if k % 97 == 50:
        return 0.03  # sub-stepped second-order filters (wn dt > 0.25)
    if k % 89 == 44:
        return 1e-5  # clamped up to DT_MIN_S
    if k % 131 == 65:
        return 0.2  # clamped down to DT_MAX_S
    return dt * (1.0 + 0.3 * math.sin(0.37 * k))


def _status_row(s: ControllerStatus | None) -> list[float]:
    if s is None:
        return [math.nan] * len(_STATUS_FIELDS)
    return [float(getattr(s, n)) for n in _STATUS_FIELDS]


_STATUS_FIELDS = tuple(f.name for f in fields(ControllerStatus) if f.name != "law")


def _law(case: str):
    return _setup(case)[0]


def _replay_tick(law, st, vs, k, dt, hold):
    excite = 100 <= k < 250
    return law.step(st, vs, _ref(k), _inj(k), _dt(k, dt), hold, excite)


def _outputs(st, out, rows) -> None:
    c = out.command
    rows["command"].append([float(getattr(c, f.name)) for f in fields(c)])
    rows["state"].append([float(getattr(st, f.name)) for f in fields(st)])
    rows["status"].append(_status_row(out.status))
    rows["finite"].append(float(out.finite))


_VEHICLE_FIELDS = tuple(f.name for f in fields(VehicleState))


def fly(case: str) -> dict[str, np.ndarray]:
    """Fly ``case`` closed loop; the inputs the law saw and what it returned, per tick.

    ``vehicle``: the measured VehicleState fields (the law's input; the rest of its inputs are
    functions of the tick number); ``command`` (4), ``state`` (the law's state fields),
    ``status``, ``finite``; ``transfer``: NDI states from ``initial_state_from`` a baseline
    command (and ``reset_integrators`` of them), with ``transfer_vehicle`` their input.
    """
    law, pl, stage = _setup(case)
    pl.set_hover(10.0, yaw=math.radians(170.0))
    dt = pl.params.dt_s
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    rng = random.Random(7)
    rows: dict[str, list] = {k: [] for k in ("vehicle", "command", "state", "status", "finite")}
    st = law.initial_state(vs, hold)
    initial_vehicle = [getattr(vs, n) for n in _VEHICLE_FIELDS]
    initial = [float(getattr(st, f.name)) for f in fields(st)]
    for k in range(TICKS):
        vs = measure(pl.vehicle_state(), rng, NoiseParams())
        if k == 200:
            vs = replace(vs, q_rad_s=math.nan)
        rows["vehicle"].append([getattr(vs, n) for n in _VEHICLE_FIELDS])
        st, out = _replay_tick(law, st, vs, k, dt, hold)
        _outputs(st, out, rows)
        cmd = rows["command"][-1]
        if stage == "torque":
            pl.step_torque(*cmd)
        else:
            pl.step_rates(*cmd)
    res = {k: np.array(v) for k, v in rows.items()}
    res["hold"] = np.array([getattr(hold, f.name) for f in fields(hold)] + [dt])
    res["initial_vehicle"] = np.array(initial_vehicle)
    res["initial"] = np.array(initial)
    if isinstance(law, Controller):
        vs = pl.vehicle_state()
        res["transfer_vehicle"] = np.array([getattr(vs, n) for n in _VEHICLE_FIELDS])
        res["transfer"] = _transfer(law, vs)
    return res


def _transfer(law: Controller, vs: VehicleState) -> np.ndarray:
    base = BaselineController(ControllerConfig(), law.hover_thrust)
    hold = HoldPoint(vs.x_m + 0.3, vs.y_m - 0.2, vs.z_m + 0.1, vs.yaw_rad - 0.1)
    bst = base.initial_state(vs, hold)
    for _ in range(5):
        bst, bout = base.step(bst, vs, _ref(100), Injection(), 0.004, hold, False)
    cmd = bout.command
    assert isinstance(cmd, RatesCommand)
    rows = []
    for ex in (False, True):
        t_st = law.initial_state_from(vs, hold, cmd, _ref(100), excite=ex)
        rows.append([float(getattr(t_st, f.name)) for f in fields(t_st)])
        rows.append([float(getattr(law.reset_integrators(t_st), f.name)) for f in fields(t_st)])
    return np.array(rows)


def replay(case: str, rec: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The law of ``case`` fed the recorded inputs (open loop: no plant, no feedback)."""
    law = _law(case)
    h = rec[f"{case}/hold"]
    hold, dt = HoldPoint(*h[:4]), float(h[4])
    vehicles = [VehicleState(*row) for row in rec[f"{case}/vehicle"]]
    rows: dict[str, list] = {k: [] for k in ("command", "state", "status", "finite")}
    st = law.initial_state(VehicleState(*rec[f"{case}/initial_vehicle"]), hold)
    st0 = st
    for k, vs in enumerate(vehicles):
        st, out = _replay_tick(law, st, vs, k, dt, hold)
        _outputs(st, out, rows)
    res = {k: np.array(v) for k, v in rows.items()}
    res["initial"] = np.array([float(getattr(st0, f.name)) for f in fields(st0)])
    if isinstance(law, Controller):
        res["transfer"] = _transfer(law, VehicleState(*rec[f"{case}/transfer_vehicle"]))
    return res


@pytest.fixture(scope="module")
def golden():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("case", CASES)
def test_step_reproduces_the_recorded_flight(golden, case):
    now = replay(case, golden)
    for key, val in now.items():
        rec = golden[f"{case}/{key}"]
        assert rec.shape == val.shape, (case, key)
        err = np.abs(val - rec) / np.maximum(1.0, np.abs(rec))
        err = np.where(np.isnan(rec) & np.isnan(val), 0.0, err)
        worst = np.unravel_index(np.nanargmax(np.where(np.isnan(err), np.inf, err)), err.shape)
        assert np.all(err <= TOL), f"{case}/{key} differs at {worst}: {val[worst]} vs {rec[worst]}"


def test_the_flights_exercise_the_branches(golden):
    """The recording is worth something only if the limits and the fault path were hit."""
    names = list(_STATUS_FIELDS)
    for case in CASES:
        s = golden[f"{case}/status"]
        ok = ~np.isnan(s[:, 0])
        assert golden[f"{case}/finite"].sum() == TICKS - 1, case
        for flag in ("sat_roll", "sat_thrust", "dt_clamped"):
            assert s[ok, names.index(flag)].any(), (case, flag)


def _write() -> None:
    DATA.parent.mkdir(exist_ok=True)
    out = {}
    for case in CASES:
        for key, val in fly(case).items():
            out[f"{case}/{key}"] = val
    np.savez_compressed(DATA, **out)
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")


if __name__ == "__main__":
    if "--write" in sys.argv:
        _write()
