"""Linear closed loop around hover from the controller code that flies (thesis section 5).

The controller is linearised numerically: ``Controller.step`` is a pure discrete-time map
``(state, measurement) -> (state', command)`` at the control rate, so central finite differences
on its explicit state (``ControllerState``, all fields but ``last_thrust``/``ticks``) and on the
measurement give ``(Ac, Bc, Cc, Dc)`` exactly up to O(eps^2). Hover, zero reference, position
feedback off (``excite=True``: the inner loop and the u, v velocity loop, as in the thesis).

The plant, per output stage (states of the airframe ``model.statespace.complete``: u q theta
v p phi r psi w, inputs in the controller's order roll, pitch, yaw, thrust):

- ``torque``: the airframe behind a first-order actuator lag (0.03 s, the emulator's) on the
  three torques and the thrust.
- ``rates`` with the model's ``rate_loop`` block: PX4's closed rate loop per axis as first order
  plus delay, rate' = (rate_sp(t - delay) - rate) / tau, in front of the airframe (its p, q, r
  rows replaced, the X_d/Y_d force of the implied torque kept); the delay as extra samples at the
  control rate (fractional part by linear interpolation between two samples); thrust through the
  actuator lag.
- ``rates`` without ``rate_loop``: PX4's default rate PID (the emulator's, ``sim.plant``) over the
  airframe and actuator lag; flagged in the result (``rate_loop_source``).

Discretised by zero-order hold at the control rate, plus one sample of transport delay between
the command and the plant (the command computed at tick k acts from tick k+1).

Margins are loop-at-a-time: the loop is cut at one point with all others closed. Inner channels
(roll, pitch, yaw, w) are cut at the plant input (the command of that axis); outer channels
(u, v) at the velocity measurement fed to the controller. ``L = -T(w -> z)`` so that the loop
closes as ``1 + L``: gain/phase margins from ``control.stability_margins``, delay margin
PM / w_gc, disk margins (balanced, skew 0) from ``control.disk_margins``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from scipy.linalg import expm

from ..config import ControllerConfig
from ..control.ndi import Controller
from ..control.types import HoldPoint, Injection, Reference
from ..model import Model
from ..state import VehicleState

__all__ = [
    "ACTUATOR_TAU_S",
    "CHANNELS",
    "MEAS",
    "ChannelMargins",
    "ClosedLoop",
    "LinearController",
    "Nominal",
    "PlantSpec",
    "analyze_nominal",
    "build_plant",
    "closed_loop",
    "damping",
    "linearize_controller",
    "loop_at",
    "make_controller",
    "plant_spec",
]

#: Actuator (torque/thrust) first-order lag of the emulator [s].
ACTUATOR_TAU_S = 0.03

#: Measurement vector fed to the controller (at hover NED velocity = body velocity).
MEAS = ("roll", "pitch", "yaw", "p", "q", "r", "u", "v", "w")
_MEAS_FIELDS = ("roll_rad", "pitch_rad", "yaw_rad", "p_rad_s", "q_rad_s", "r_rad_s",
                "vx_m_s", "vy_m_s", "vz_m_s")
#: Commands (controller outputs = plant inputs).
CMDS = ("roll", "pitch", "yaw", "thrust")

#: Channel -> (where the loop is cut, index): inner at the plant input, outer at the measurement.
CHANNELS: dict[str, tuple[str, int]] = {
    "roll": ("input", 0), "pitch": ("input", 1), "yaw": ("input", 2), "w": ("input", 3),
    "u": ("meas", 6), "v": ("meas", 7),
}

# airframe state indices in model.statespace.complete: u q theta v p phi r psi w
_U, _Q, _TH, _V, _P, _PH, _R, _PS, _W = range(9)
#: airframe states -> measurement rows
_MEAS_OF_STATE = (_PH, _TH, _PS, _P, _Q, _R, _U, _V, _W)


# --------------------------------------------------------------------------- controller

def make_controller(config: ControllerConfig, model: Model, output: str | None = None,
                    rates_stage: str | None = None) -> Any:
    """The controller that ``fly`` would build for ``config``: the NDI (``law: ndi``) inverting
    ``model`` in stage ``output`` (rates stage ``rates_stage``: inversion | ideal, default the
    config's), or the baseline cascade (``law: baseline``, rates only, no model), hover trim
    g/|Z_d| of ``model``."""
    law = getattr(config, "law", "ndi")
    if law == "baseline":
        from ..control.baseline import BaselineController

        return BaselineController(config, model.hover_thrust)
    if rates_stage is not None:
        return Controller(config, model, model.hover_thrust, output, rates_stage)
    return Controller(config, model, model.hover_thrust, output)


@dataclass(frozen=True)
class LinearController:
    """x[k+1] = A x + B y + Br r, c = C x + D y + Dr r; y in :data:`MEAS` order, c in
    :data:`CMDS` order, r the reference (u, v, w [m/s], yaw offset [rad])."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    dt: float
    Br: np.ndarray | None = None
    Dr: np.ndarray | None = None
    #: controller states that never reach the command at hover (dropped: unobservable)
    dropped: tuple[str, ...] = ()

    def response(self, z: np.ndarray) -> np.ndarray:
        """Frequency response (nw, 4, 9) at points ``z``."""
        n = self.A.shape[0]
        Z = np.asarray(z, complex)[:, None, None]
        X = np.linalg.solve(Z * np.eye(n) - self.A, np.broadcast_to(self.B, (Z.shape[0],) + self.B.shape))
        return self.C @ X + self.D


def linearize_controller(controller: Any, dt: float, eps: float = 1e-6) -> LinearController:
    """Central finite differences of ``controller.step`` around hover (zero reference).

    States that never reach the command (the unobservable part, e.g. the yaw-rate integrator
    of the rates stage) are dropped and listed in ``dropped``.
    """
    veh0 = VehicleState(z_m=-5.0)
    hold = HoldPoint(0.0, 0.0, -5.0, 0.0)
    ref, inj = Reference(), Injection()
    x0 = controller.initial_state(veh0, hold)
    names = [f.name for f in fields(x0) if f.name not in ("last_thrust", "ticks")
             and isinstance(getattr(x0, f.name), float)]
    base = np.array([float(getattr(x0, n)) for n in names])

    def f(x: np.ndarray, y: np.ndarray, r: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        st = _replace(x0, dict(zip(names, x)))
        kw = {fn: float(v) for fn, v in zip(_MEAS_FIELDS, y)}
        veh = VehicleState(z_m=-5.0, **kw)
        rf = ref if r is None else Reference(*(float(v) for v in r))
        new, out = controller.step(st, veh, rf, inj, dt, hold, True)
        if not out.finite:
            raise ValueError(f"controller not finite at hover: {out.fault}")
        c = out.command
        cmd = np.array([_cmd(c, i) for i in range(4)])
        return np.array([float(getattr(new, n)) for n in names]), cmd

    y0 = np.zeros(9)
    nx = len(names)
    A = np.zeros((nx, nx)); B = np.zeros((nx, 9)); C = np.zeros((4, nx)); D = np.zeros((4, 9))
    for j in range(nx):
        h = eps * max(1.0, abs(base[j]))
        xp, xm = base.copy(), base.copy()
        xp[j] += h; xm[j] -= h
        (a1, c1), (a2, c2) = f(xp, y0), f(xm, y0)
        A[:, j] = (a1 - a2) / (2 * h); C[:, j] = (c1 - c2) / (2 * h)
    for j in range(9):
        yp, ym = y0.copy(), y0.copy()
        yp[j] += eps; ym[j] -= eps
        (a1, c1), (a2, c2) = f(base, yp), f(base, ym)
        B[:, j] = (a1 - a2) / (2 * eps); D[:, j] = (c1 - c2) / (2 * eps)
    Br = np.zeros((nx, 4)); Dr = np.zeros((4, 4))
    for j in range(4):
        rp, rm = np.zeros(4), np.zeros(4)
        rp[j] += eps; rm[j] -= eps
        (a1, c1), (a2, c2) = f(base, y0, rp), f(base, y0, rm)
        Br[:, j] = (a1 - a2) / (2 * eps); Dr[:, j] = (c1 - c2) / (2 * eps)
    A, B, C, Br, kept = _observable_part(A, B, C, Br)
    states = tuple(names[i] for i in kept) if kept is not None else tuple(
        f"z{i}" for i in range(A.shape[0]))
    dropped = () if kept is None or len(kept) == nx else tuple(
        n for i, n in enumerate(names) if i not in kept)
    return LinearController(A, B, C, D, states, dt, Br, Dr, dropped)


def _observable_part(A: np.ndarray, B: np.ndarray, C: np.ndarray, Br: np.ndarray,
                     tol: float = 1e-9) -> tuple[np.ndarray, ...]:
    """Drop the controller states that can never reach the command: the unobservable subspace
    of (A, C), the largest A-invariant subspace in ker C (N_0 = ker C, N_k+1 = {x in N_k :
    A x in N_k}; written by hand, robust where the observability matrix of A ~ I is not).
    In the new coordinates x_o = Q' x the rest is exact: Q' A N = 0, C N = 0. Returns the
    reduced (A, B, C, Br) and the kept state indices when the reduction only drops states
    (axis-aligned), else None."""
    n = A.shape[0]
    _, s, vt = np.linalg.svd(C)
    rank = int(np.sum(s > tol * max(1.0, s[0] if s.size else 1.0)))
    N = vt[rank:].T  # basis of ker C
    while N.shape[1] > 0:
        R = A @ N - N @ (N.T @ A @ N)
        _, s2, vt2 = np.linalg.svd(R)
        r2 = int(np.sum(s2 > tol * max(1.0, np.max(np.abs(A)))))
        if r2 == 0:
            break
        N = N @ vt2[r2:].T
    if N.shape[1] == 0:
        return A, B, C, Br, tuple(range(n))
    # axis-aligned: every unobservable direction is a set of whole states
    support = np.nonzero(np.max(np.abs(N), axis=1) > 1e-6)[0]
    if len(support) == N.shape[1]:
        keep = np.array([i for i in range(n) if i not in set(support)], dtype=int)
        return A[np.ix_(keep, keep)], B[keep], C[:, keep], Br[keep], tuple(int(i) for i in keep)
    u, _s, _vt = np.linalg.svd(N, full_matrices=True)
    Q = u[:, N.shape[1]:]  # orthonormal complement: the observable coordinates
    return Q.T @ A @ Q, Q.T @ B, C @ Q, Q.T @ Br, None


def _cmd(c: Any, i: int) -> float:
    if hasattr(c, "roll_rate_rad_s"):
        return float((c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s, c.thrust)[i])
    return float((c.roll, c.pitch, c.yaw, c.thrust)[i])


def _replace(st: Any, values: dict[str, float]) -> Any:
    kw = {f.name: getattr(st, f.name) for f in fields(st)}
    kw.update(values)
    return type(st)(**kw)


# --------------------------------------------------------------------------- plant

@dataclass(frozen=True)
class PlantSpec:
    """Numbers that define the linear plant: airframe parameter values, the output stage, and
    the rate loop (``tau_s``, ``delay_s`` per roll/pitch/yaw; None: PX4 default rate PID)."""

    values: dict[str, float]
    g: float
    output: str
    tau_s: tuple[float, float, float] | None = None
    delay_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    actuator_tau_s: float = ACTUATOR_TAU_S

    @property
    def rate_loop_source(self) -> str:
        if self.output == "torque":
            return "none (torque stage)"
        return "model rate_loop" if self.tau_s is not None else "PX4 default rate PID (model has no rate_loop)"


def plant_spec(model: Model, output: str) -> PlantSpec:
    rl = model.rate_loop
    tau = delay = None
    if rl is not None:
        tau = tuple(float(rl.axis(a).tau_s.value) for a in ("roll", "pitch", "yaw"))
        delay = tuple(float(rl.axis(a).delay_s.value) for a in ("roll", "pitch", "yaw"))
    return PlantSpec(model.values(), model.g, output, tau, delay or (0.0, 0.0, 0.0))  # type: ignore[arg-type]


def _continuous(spec: PlantSpec) -> tuple[np.ndarray, np.ndarray]:
    """Continuous plant (A, B); inputs roll, pitch, yaw, thrust (the delayed commands)."""
    v, g, ta = spec.values, spec.g, spec.actuator_tau_s
    A0 = np.zeros((9, 9))
    A0[_U, [_U, _Q, _TH]] = v["X_u"], v["X_q"], -g
    A0[_Q, [_U, _Q]] = v["M_u"], v["M_q"]
    A0[_TH, _Q] = 1.0
    A0[_V, [_V, _P, _PH]] = v["Y_v"], v["Y_p"], g
    A0[_P, [_V, _P]] = v["L_v"], v["L_p"]
    A0[_PH, _P] = 1.0
    A0[_R, _R] = v["N_r"]
    A0[_PS, _R] = 1.0
    A0[_W, _W] = v["Z_w"]
    # control derivative columns per torque axis: (rate row, force row, force derivative)
    ctl = ((_P, _V, v["L_d"], v["Y_d"]), (_Q, _U, v["M_d"], v["X_d"]), (_R, None, v["N_d"], 0.0))
    if spec.output == "torque":
        n = 13
        A = np.zeros((n, n)); B = np.zeros((n, 4))
        A[:9, :9] = A0
        for i, (rr, fr, kd, kf) in enumerate(ctl):
            A[rr, 9 + i] = kd
            if fr is not None:
                A[fr, 9 + i] = kf
        A[_W, 12] = v["Z_d"]
        for i in range(4):
            A[9 + i, 9 + i] = -1.0 / ta
            B[9 + i, i] = 1.0 / ta
        return A, B
    if spec.tau_s is not None:
        # rate' = (sp - rate)/tau replaces the rate row; the implied torque
        # d = (rate' - A0[rate] x) / k_d also pushes the force row by k_f d
        n = 10
        A = np.zeros((n, n)); B = np.zeros((n, 4))
        A[:9, :9] = A0
        for i, (rr, fr, kd, kf) in enumerate(ctl):
            tau = spec.tau_s[i]
            row = np.zeros(n); row[rr] = -1.0 / tau
            brow = np.zeros(4); brow[i] = 1.0 / tau
            if fr is not None:
                implied = (row - A[rr]) / kd
                A[fr] += kf * implied
                B[fr] += kf * brow / kd
            A[rr] = row
            B[rr] = brow
        A[_W, 9] = v["Z_d"]
        A[9, 9] = -1.0 / ta
        B[9, 3] = 1.0 / ta
        return A, B
    # PX4 default rate PID (sim.plant.PlantParams) -> actuator lag -> airframe.
    # torque_cmd = P (sp - rate) + I int(sp - rate) - D rate'   (D on the measured rate)
    from ..sim.plant import PlantParams

    pp = PlantParams()
    gains = (pp.roll_rate, pp.pitch_rate, pp.yaw_rate)
    n = 16  # airframe 9, actuators 4 (9..12), rate integrators 3 (13..15)
    A = np.zeros((n, n)); B = np.zeros((n, 4))
    A[:9, :9] = A0
    for i, (rr, fr, kd, kf) in enumerate(ctl):
        A[rr, 9 + i] = kd
        if fr is not None:
            A[fr, 9 + i] = kf
    A[_W, 12] = v["Z_d"]
    for i, (rr, _fr, _kd, _kf) in enumerate(ctl):
        gn = gains[i]
        # a' = (cmd - a)/ta, cmd = P(sp - x_rr) + I z - D x_rr'
        cmd_row = np.zeros(n); cmd_row[rr] = -gn.p; cmd_row[13 + i] = gn.i
        cmd_row -= gn.d * A[rr]
        A[9 + i] = cmd_row / ta
        A[9 + i, 9 + i] -= 1.0 / ta
        B[9 + i, i] = gn.p / ta
        A[13 + i, rr] = -1.0
        B[13 + i, i] = 1.0
    A[12, 12] = -1.0 / ta
    B[12, 3] = 1.0 / ta
    return A, B


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = expm(M)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class DiscretePlant:
    """x[k+1] = A x + B c, y = C x (c: commands at tick k; the transport delay is inside)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float
    n_airframe: int  # number of continuous-part states (they come first)
    Bd: np.ndarray | None = None  # ZOH input matrix of the continuous part (applied inputs)
    E: np.ndarray | None = None   # applied inputs = E @ delay-line states


def build_plant(spec: PlantSpec, dt: float, chain: int | None = None) -> DiscretePlant:
    """Discrete plant with the one-sample transport delay and, in the rates stage with a
    ``rate_loop``, the rate-loop delay as extra samples. ``chain``: delay-line length per input
    (default: just long enough; pass the same value for equal-size Monte Carlo matrices)."""
    Ac, Bc = _continuous(spec)
    Ad, Bd = _zoh(Ac, Bc, dt)
    total = [1.0, 1.0, 1.0, 1.0]
    if spec.output == "rates" and spec.tau_s is not None:
        total = [1.0 + max(0.0, d) / dt for d in spec.delay_s] + [1.0]
    need = max(_slots(t) for t in total)
    L = need if chain is None else max(chain, need)
    nc, m = Ad.shape[0], 4
    ns = L * m
    # delay line: s_{i,1}[k+1] = c_i[k], s_{i,j}[k+1] = s_{i,j-1}[k]; applied (1-f) s_n + f s_{n+1}
    S = np.zeros((ns, ns)); Sin = np.zeros((ns, m)); E = np.zeros((m, ns))
    for i in range(m):
        base = i * L
        Sin[base, i] = 1.0
        for j in range(1, L):
            S[base + j, base + j - 1] = 1.0
        nfl = math.floor(total[i]); f = total[i] - nfl
        E[i, base + nfl - 1] += 1.0 - f
        if f > 1e-12:
            E[i, base + nfl] += f
    A = np.zeros((nc + ns, nc + ns))
    A[:nc, :nc] = Ad
    A[:nc, nc:] = Bd @ E
    A[nc:, nc:] = S
    B = np.zeros((nc + ns, m)); B[nc:] = Sin
    C = np.zeros((9, nc + ns))
    for r, s in enumerate(_MEAS_OF_STATE):
        C[r, s] = 1.0
    return DiscretePlant(A, B, C, dt, nc, Bd, E)


def _slots(total: float) -> int:
    """Delay-line slots for a delay of ``total`` samples (no unused slot: it would be an
    unobservable Jordan block at z = 0)."""
    n = math.floor(total)
    return n + (1 if total - n > 1e-12 else 0)


def delay_chain_length(specs: list[PlantSpec], dt: float) -> int:
    """Delay-line length that fits every spec (for stacked Monte Carlo matrices)."""
    worst = 1.0
    for s in specs:
        if s.output == "rates" and s.tau_s is not None:
            worst = max(worst, 1.0 + max(0.0, max(s.delay_s)) / dt)
    return _slots(worst)


# --------------------------------------------------------------------------- closed loop

@dataclass(frozen=True)
class ClosedLoop:
    A: np.ndarray
    plant: DiscretePlant
    ctrl: LinearController

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


def closed_loop(plant: DiscretePlant, ctrl: LinearController) -> ClosedLoop:
    return ClosedLoop(_acl(plant.A, plant.B, plant.C, ctrl), plant, ctrl)


def _acl(Ap: np.ndarray, Bp: np.ndarray, Cp: np.ndarray, k: LinearController) -> np.ndarray:
    """Closed-loop matrix; works on stacked plants (..., n, n) too."""
    n = Ap.shape[-1]; nk = k.A.shape[0]
    lead = Ap.shape[:-2]
    A = np.zeros(lead + (n + nk, n + nk))
    A[..., :n, :n] = Ap + Bp @ k.D @ Cp
    A[..., :n, n:] = Bp @ k.C
    A[..., n:, :n] = k.B @ Cp
    A[..., n:, n:] = k.A
    return A


@dataclass(frozen=True)
class LoopSS:
    """A discrete SISO loop transfer L = C (zI - A)^-1 B + D, sample time ``dt``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    def response(self, omega: np.ndarray) -> np.ndarray:
        """L(e^(j w dt)) for w [rad/s]."""
        z = np.exp(1j * np.asarray(omega, float) * self.dt)
        n = self.A.shape[0]
        X = np.linalg.solve(z[:, None, None] * np.eye(n) - self.A,
                            np.broadcast_to(self.B, (len(z),) + self.B.shape))
        return (self.C @ X)[:, 0, 0] + self.D[0, 0]

    def to_control(self) -> Any:
        """As a ``control.StateSpace`` (python-control imported only here: it costs seconds)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, self.dt)


def loop_at(cl: ClosedLoop, channel: str) -> LoopSS:
    """Loop transfer L with the loop cut at ``channel`` (closes as 1 + L)."""
    where, i = CHANNELS[channel]
    p, k = cl.plant, cl.ctrl
    nk = k.A.shape[0]
    if where == "input":
        # cut the command of axis i: w replaces it into the plant, z = what the controller sends
        Bp_cut = p.B.copy(); Bp_cut[:, i] = 0.0
        A = _acl(p.A, Bp_cut, p.C, k)
        Bw = np.concatenate([p.B[:, i], np.zeros(nk)])[:, None]
        Cz = np.concatenate([k.D[i] @ p.C, k.C[i]])[None, :]
        Dz = np.zeros((1, 1))
    else:
        Cp_cut = p.C.copy(); Cp_cut[i] = 0.0
        A = _acl(p.A, p.B, Cp_cut, k)
        Bw = np.concatenate([p.B @ k.D[:, i], k.B[:, i]])[:, None]
        Cz = np.concatenate([p.C[i], np.zeros(nk)])[None, :]
        Dz = np.zeros((1, 1))
    return LoopSS(A, Bw, -Cz, -Dz, p.dt)


def damping(z: np.ndarray, dt: float) -> np.ndarray:
    """Damping ratio of discrete poles via s = ln(z)/dt (poles at z ~ 0: 1)."""
    z = np.asarray(z, dtype=complex)
    out = np.ones(z.shape)
    nz = np.abs(z) > 1e-12
    s = np.log(z[nz]) / dt
    mag = np.abs(s)
    out[nz] = np.where(mag > 0, -s.real / np.where(mag > 0, mag, 1.0), -np.sign(s.real + 0.0))
    return out


@dataclass(frozen=True)
class ChannelMargins:
    """Loop-at-a-time margins of one channel. Gain margin as a factor (inf: none), phase margin
    [deg], delay margin [s], crossover frequencies [rad/s], disk margin alpha (skew 0) and the
    disk-based gain [factor] and phase [deg] margins."""

    channel: str
    gain_margin: float
    phase_margin_deg: float
    delay_margin_s: float
    w_gain_cross_rad_s: float
    w_phase_cross_rad_s: float
    disk_margin: float
    disk_gain_margin: float
    disk_phase_margin_deg: float

    @property
    def gain_margin_db(self) -> float:
        return 20.0 * math.log10(self.gain_margin) if 0 < self.gain_margin < math.inf else (
            math.inf if self.gain_margin == math.inf else -math.inf)

    def as_dict(self) -> dict[str, float]:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "channel"}
        d["gain_margin_db"] = self.gain_margin_db
        return {k: _finite(v) for k, v in d.items()}


def _finite(v: float) -> float | None:
    """JSON-safe: inf/nan -> None."""
    return float(v) if math.isfinite(v) else None


def margins_of(L: LoopSS, channel: str, omega: np.ndarray) -> ChannelMargins:
    """Margins of the loop ``L`` on the grid ``omega`` [rad/s], from its frequency response.

    Written by hand (python-control's stability_margins and disk_margins give the same numbers,
    a test checks it, but importing python-control costs seconds, too slow for ``fly``'s
    pre-flight check). Gain margin: at the phase crossovers (Im L = 0, Re L < 0, linear
    interpolation), the one closest to 0 dB; phase margin: at the gain crossovers (|L| = 1,
    interpolated in log |L|), the smallest; delay margin PM / w_gc; disk margin (skew 0):
    alpha = 1 / max |S - 1/2|, S = 1/(1 + L).
    """
    w = np.asarray(omega, float)
    Lw = L.response(w)
    mag = np.abs(Lw)
    gm, wpc = math.inf, math.nan
    im, re = Lw.imag, Lw.real
    for k in np.nonzero(im[:-1] * im[1:] <= 0.0)[0]:
        t = im[k] / (im[k] - im[k + 1]) if im[k] != im[k + 1] else 0.0
        x = re[k] + t * (re[k + 1] - re[k])
        if x < 0.0:
            g = 1.0 / -x
            if abs(math.log(g)) < abs(math.log(gm)) if math.isfinite(gm) else True:
                gm, wpc = g, w[k] + t * (w[k + 1] - w[k])
    pm, wgc = math.inf, math.nan
    lm = np.log(np.maximum(mag, 1e-300))
    for k in np.nonzero(lm[:-1] * lm[1:] <= 0.0)[0]:
        t = lm[k] / (lm[k] - lm[k + 1]) if lm[k] != lm[k + 1] else 0.0
        ph0, ph1 = np.angle(Lw[k]), np.angle(Lw[k + 1])
        d = (ph1 - ph0 + math.pi) % (2 * math.pi) - math.pi
        ph = math.degrees(ph0 + t * d)
        p = (ph + 180.0) % 360.0
        p = p - 360.0 if p > 180.0 else p
        if abs(p) < abs(pm):
            pm, wgc = p, w[k] + t * (w[k + 1] - w[k])
    dm = math.inf
    if math.isfinite(pm) and math.isfinite(wgc) and wgc > 0:
        dm = math.radians(pm) / wgc if pm > 0 else 0.0
    S = 1.0 / (1.0 + Lw)
    alpha = float(1.0 / np.max(np.abs(S - 0.5)))
    dgm, dpm = disk_gain_phase(alpha)
    return ChannelMargins(channel, gm, pm, dm, wgc, wpc, alpha, dgm, dpm)


def disk_gain_phase(alpha: float, skew: float = 0.0) -> tuple[float, float]:
    """Disk-based gain margin [factor] and phase margin [deg] of disk margin ``alpha``
    (Seiler, Packard, Gahinet 2020, skew 0: gain (2 + a)/(2 - a), phase 2 atan(a/2))."""
    if skew != 0.0:
        raise NotImplementedError("skew != 0")
    if alpha >= 2.0:
        return math.inf, 90.0 if alpha == 2.0 else math.degrees(2 * math.atan(alpha / 2))
    return (2.0 + alpha) / (2.0 - alpha), math.degrees(2.0 * math.atan(alpha / 2.0))


@dataclass(frozen=True)
class Nominal:
    """Nominal linear analysis: closed-loop poles (discrete z), stability, margins per channel."""

    stable: bool
    poles: np.ndarray
    dt: float
    margins: dict[str, ChannelMargins]
    weakest_channel: str
    unstable_channels: tuple[str, ...] = ()
    rate_loop_source: str = ""
    notes: tuple[str, ...] = field(default=())

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.poles)))

    @property
    def worst_damping(self) -> float:
        return float(np.min(damping(self.poles, self.dt)))


def frequency_grid(dt: float, fmin: float = 0.01, fmax: float | None = None, n: int = 400) -> np.ndarray:
    nyq = math.pi / dt
    top = min(fmax if fmax is not None else nyq * 0.999, nyq * 0.999)
    return np.logspace(math.log10(fmin), math.log10(top), n)


#: axis -> airframe states that belong to it (for naming the unstable channel)
_AXIS_STATES = {"roll": (_P, _PH), "pitch": (_Q, _TH), "yaw": (_R, _PS), "w": (_W,), "u": (_U,), "v": (_V,)}


def unstable_channels(cl: ClosedLoop) -> tuple[str, ...]:
    """Channels whose airframe states carry the eigenvectors of the unstable poles."""
    lam, vec = np.linalg.eig(cl.A)
    out: list[str] = []
    for j in np.nonzero(np.abs(lam) >= 1.0 - 1e-9)[0]:
        v = np.abs(vec[:9, j])
        score = {ch: float(np.max(v[list(ix)])) for ch, ix in _AXIS_STATES.items()}
        # angle/rate states dominate over the velocity one when both move
        ch = max(score, key=score.get)  # type: ignore[arg-type]
        if ch not in out:
            out.append(ch)
    return tuple(out)


def analyze_nominal(
    model: Model,
    config: ControllerConfig,
    plant: Model | None = None,
    output: str | None = None,
    rate_hz: float | None = None,
    omega: np.ndarray | None = None,
    channels: tuple[str, ...] = tuple(CHANNELS),
    rates_stage: str | None = None,
) -> tuple[Nominal, ClosedLoop]:
    """Item 1: the nominal linear closed loop of ``config``'s controller inverting ``model`` and
    flying ``plant`` (default ``model``), its poles and loop-at-a-time margins."""
    stage = output or config.output
    hz = float(rate_hz or config.rate_hz)
    dt = 1.0 / hz
    if getattr(config, "law", "ndi") == "baseline":
        stage = "rates"
    ctrl = linearize_controller(make_controller(config, model, stage, rates_stage), dt)
    spec = plant_spec(plant or model, stage)
    cl = closed_loop(build_plant(spec, dt), ctrl)
    poles = cl.poles
    stable = bool(np.max(np.abs(poles)) < 1.0 - 1e-9)
    w = omega if omega is not None else frequency_grid(dt, n=1000)
    margins = {ch: margins_of(loop_at(cl, ch), ch, w) for ch in channels}
    bad = () if stable else unstable_channels(cl)
    if not stable and bad:
        weakest = bad[0]
    else:
        weakest = min(margins, key=lambda c: margins[c].disk_margin) if margins else ""
    notes = []
    if stage == "rates" and spec.tau_s is None:
        notes.append("the plant model has no rate_loop block: PX4's default rate PID over the "
                     "airframe stands in for the vehicle's rate loop")
    return Nominal(stable, poles, dt, margins, weakest, bad, spec.rate_loop_source, tuple(notes)), cl
