"""Open-loop uncertainty (thesis 5.1) and Monte Carlo over the identified sigmas (thesis 5.2).

The controller is the nominal one (it inverts ``model``); the plant is drawn N times from the
``plant`` model's sigmas (``Model.perturbed`` with a seeded ``numpy.random.Generator``, then the
``rate_loop`` tau/delay with the same generator): reproducible by seed. Closed-loop poles of all
samples in one batched ``numpy.linalg.eigvals`` on the stacked matrices. Per sample, one
normalized coprime factorization of the plant gives, on one frequency grid, the nu-gap to the
nominal plant and the plant response for the loop-at-a-time margins (S_ii of the input or output
sensitivity: the loop cut at channel i with the others closed). Step-response envelopes from the
first ``step_samples`` samples, simulated together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..config import ControllerConfig
from ..model import Model
from ..model.params import AXES
from .linear import (
    CHANNELS,
    PlantSpec,
    _acl,
    build_plant,
    damping,
    delay_chain_length,
    linearize_controller,
    make_controller,
    plant_spec,
)
from .nugap import b_margin, dare, graphs, unit_circle_grid, winding_ok

__all__ = ["MonteCarloResult", "OpenLoopUncertainty", "draw_specs", "inverted_open_loop",
           "monte_carlo"]

#: step-response channels: reference index, measurement index (MEAS order)
STEP_CHANNELS = {"u": (0, 6), "v": (1, 7), "w": (2, 8), "yaw": (3, 2)}


def draw_specs(plant: Model, output: str, samples: int, seed: int, scale: float = 1.0) -> list[PlantSpec]:
    """``samples`` perturbed plant specs; each parameter ~ N(value, (scale sigma)^2)."""
    rng = np.random.default_rng(seed)
    base = plant_spec(plant, output)
    out = []
    rl = plant.rate_loop
    for _ in range(samples):
        m = plant.perturbed(rng, scale)
        spec = replace(base, values=m.values())
        if rl is not None:
            taus, delays = [], []
            for ax in ("roll", "pitch", "yaw"):
                a = rl.axis(ax)
                taus.append(max(1e-3, a.tau_s.value + scale * a.tau_s.sigma * float(rng.standard_normal())))
                delays.append(max(0.0, a.delay_s.value + scale * a.delay_s.sigma * float(rng.standard_normal())))
            if spec.tau_s is not None:
                spec = replace(spec, tau_s=tuple(taus), delay_s=tuple(delays))  # type: ignore[arg-type]
        out.append(spec)
    return out


@dataclass(frozen=True)
class MonteCarloResult:
    """Per-sample arrays (length ``samples``) and the nominal references.

    ``stable``, ``spectral_radius``, ``worst_damping`` (min damping ratio of the closed-loop
    poles, s = ln z / dt); ``poles`` (samples, n) discrete; ``disk_margin`` / ``phase_margin_deg``
    per channel (0 / nan for unstable samples); ``nu_gap`` to the nominal plant and ``b_pc`` =
    b(P_nominal, C); ``steps``: channel -> (t [s], min, max, nominal) of the unit-step responses.
    """

    samples: int
    seed: int
    dt: float
    stable: np.ndarray
    spectral_radius: np.ndarray
    worst_damping: np.ndarray
    poles: np.ndarray
    nominal_poles: np.ndarray
    disk_margin: dict[str, np.ndarray]
    phase_margin_deg: dict[str, np.ndarray]
    nu_gap: np.ndarray
    b_pc: float
    nominal_stable: bool
    steps: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def fraction_stable(self) -> float:
        return float(np.mean(self.stable)) if self.samples else math.nan

    @property
    def fraction_guaranteed(self) -> float:
        """Fraction of samples with delta_nu < b(P, C) (stability guaranteed by the gap)."""
        return float(np.mean(self.nu_gap < self.b_pc)) if self.samples else math.nan


def monte_carlo(
    model: Model,
    config: ControllerConfig,
    plant: Model | None = None,
    output: str | None = None,
    rate_hz: float | None = None,
    samples: int = 1000,
    seed: int = 0,
    n_freq: int = 200,
    with_nugap: bool = True,
    step_samples: int = 100,
    step_horizon_s: float = 4.0,
    chunk: int = 50,
    rates_stage: str | None = None,
) -> MonteCarloResult:
    """Monte Carlo of the linear closed loop over ``samples`` plants drawn from ``plant``."""
    stage = output or config.output
    dt = 1.0 / float(rate_hz or config.rate_hz)
    pl = plant or model
    if getattr(config, "law", "ndi") == "baseline":
        stage = "rates"
    ctrl = linearize_controller(make_controller(config, model, stage, rates_stage), dt)
    nominal = plant_spec(pl, stage)
    specs = draw_specs(pl, stage, samples, seed)
    chain = delay_chain_length([nominal] + specs, dt)
    P0 = build_plant(nominal, dt, chain)
    plants = [build_plant(s, dt, chain) for s in specs]
    n = P0.A.shape[0]
    Ap = np.empty((samples, n, n)); Bp = np.empty((samples, n, 4))
    for i, p in enumerate(plants):
        Ap[i], Bp[i] = p.A, p.B
    Cp = P0.C
    Acl = _acl(Ap, Bp, Cp, ctrl) if samples else np.zeros((0, 1, 1))
    poles = np.linalg.eigvals(Acl) if samples else np.zeros((0, 1), complex)
    nom_poles = np.linalg.eigvals(_acl(P0.A, P0.B, Cp, ctrl))
    rho = np.max(np.abs(poles), axis=1) if samples else np.zeros(0)
    stable = rho < 1.0 - 1e-9
    zeta = np.min(damping(poles, dt), axis=1) if samples else np.zeros(0)
    nominal_stable = bool(np.max(np.abs(nom_poles)) < 1.0 - 1e-9)

    # ---- frequency-domain part: nu-gap and loop-at-a-time margins, in chunks of samples
    w = unit_circle_grid(dt, n_freq)
    z = np.exp(1j * w * dt)
    K = ctrl.response(z[1:])  # skip w = 0 (integrators): margins only
    G0 = graphs(P0.A[None], P0.B[None], Cp, z)[0]
    Pn = _plant_of(G0[None, 1:], 9)[0]
    b_pc, _ = b_margin(Pn, K, nominal_stable)
    dm = {c: np.zeros(samples) for c in CHANNELS}
    pm = {c: np.full(samples, np.nan) for c in CHANNELS}
    gap = np.ones(samples)
    G0h = np.conj(np.swapaxes(G0, -1, -2))
    for lo in range(0, samples, chunk):
        hi = min(samples, lo + chunk)
        G = _graphs_structured(Ap[lo:hi], Bp[lo:hi], Cp, z, P0.n_airframe, chain)
        if with_nugap:
            KK = G0h[None] @ G
            smin = np.clip(np.linalg.svd(KK, compute_uv=False)[..., -1], 0.0, 1.0)
            kappa = np.sqrt(1.0 - smin**2)
            ok = winding_ok(np.linalg.det(KK))
            gap[lo:hi] = np.where(ok, np.max(kappa, axis=1), 1.0)
        P = _plant_of(G[:, 1:], 9)
        _loop_margins(P, K, slice(lo, hi), stable[lo:hi], dm, pm)
    steps = _steps(Acl[: min(step_samples, samples)], Bp[: min(step_samples, samples)], P0, ctrl,
                   step_horizon_s, dt)
    return MonteCarloResult(samples, seed, dt, stable, rho, zeta, poles, nom_poles, dm, pm, gap,
                            b_pc, nominal_stable, steps)


def _graphs_structured(A: np.ndarray, B: np.ndarray, C: np.ndarray, z: np.ndarray, nc: int,
                       L: int) -> np.ndarray:
    """``nugap.graphs`` for plants built by ``build_plant`` (continuous part of ``nc`` states,
    then a delay line of ``L`` slots per input), without solving the delay line: its states are
    z^-j times the command. With T = F (zI - A)^-1 B: M = (I - T)^-1 R^-1/2, N = P M
    (the identity (zI - A - BF)^-1 B = (zI - A)^-1 B (I - T)^-1). The point z = 1 (integrators)
    goes through the full solve. Same result as ``graphs`` (a test checks it), a fraction of the
    cost when the delay line is long."""
    S, n, m = B.shape
    X = dare(A, B, C.T @ C)
    Bt = np.swapaxes(B, 1, 2)
    R = np.eye(m) + Bt @ X @ B
    F = -np.linalg.solve(R, Bt @ X @ A)
    wv, V = np.linalg.eigh(R)
    Rm12 = (V * wv[:, None, :] ** -0.5) @ np.swapaxes(V, 1, 2)
    Ad, BdE = A[:, :nc, :nc], A[:, :nc, nc:]
    Z = np.asarray(z, complex)
    rest = np.abs(Z - 1.0) > 1e-12
    Zr = Z[rest]
    nw = len(Zr)
    # delay-line states per unit command: slot j (1..L) of input i holds z^-j
    Xch = np.zeros((nw, n - nc, m), complex)
    for i in range(m):
        for j in range(L):
            Xch[:, i * L + j, i] = Zr ** -(j + 1)
    rhs = BdE[:, None] @ Xch[None]  # (S, nw, nc, m)
    Xc = np.linalg.solve(Zr[None, :, None, None] * np.eye(nc) - Ad[:, None], rhs)
    T = F[:, None, :, :nc] @ Xc + F[:, None, :, nc:] @ Xch[None]
    Minv = np.linalg.solve(np.eye(m) - T, np.broadcast_to(Rm12[:, None], T.shape).astype(complex))
    P = C[None, None, :, :nc] @ Xc
    out = np.empty((S, len(Z), C.shape[0] + m, m), complex)
    out[:, rest] = np.concatenate([P @ Minv, Minv], axis=2)
    if np.any(~rest):
        out[:, ~rest] = graphs(A, B, C, Z[~rest])
    return out


def _plant_of(G: np.ndarray, p: int) -> np.ndarray:
    """P = N M^-1 from graph symbols (S, nw, p + m, m)."""
    N, M = G[..., :p, :], G[..., p:, :]
    return np.swapaxes(np.linalg.solve(np.swapaxes(M, -1, -2), np.swapaxes(N, -1, -2)), -1, -2)


def _loop_margins(P: np.ndarray, K: np.ndarray, sl: slice, stable: np.ndarray, dm: dict,
                  pm: dict) -> None:
    """Disk and phase margins per channel for the samples P (c, nw, 9, 4) with K (nw, 4, 9)."""
    Sin = np.linalg.inv(np.eye(4) - K[None] @ P)  # (c, nw, 4, 4)
    for ch, (where, j) in CHANNELS.items():
        if where == "input":
            s = Sin[..., j, j]
        else:  # (I - P K)^-1 = I + P (I - K P)^-1 K
            s = 1.0 + np.einsum("cwa,cwab,wb->cw", P[..., j, :], Sin, K[:, :, j])
        alpha = 1.0 / np.max(np.abs(s - 0.5), axis=1)
        L = 1.0 / s - 1.0
        mag = np.abs(L)
        crosses = (mag[:, :-1] - 1.0) * (mag[:, 1:] - 1.0) <= 0.0
        ph = np.abs(np.degrees(np.angle(-L[:, :-1])))
        pmv = np.where(crosses, ph, np.inf).min(axis=1)
        dm[ch][sl] = np.where(stable, alpha, 0.0)
        pm[ch][sl] = np.where(stable, pmv, np.nan)


def _steps(Acl: np.ndarray, Bp: np.ndarray, P0, ctrl, horizon: float, dt: float) -> dict:
    """Unit-step responses of u, v, w [m/s] and yaw [rad] to their references."""
    ns = Acl.shape[0]
    if ns == 0 or ctrl.Br is None:
        return {}
    n = P0.A.shape[0]
    Br = np.zeros((ns, Acl.shape[1], 4))
    Br[:, :n] = Bp @ ctrl.Dr
    Br[:, n:] = ctrl.Br
    A0 = _acl(P0.A, P0.B, P0.C, ctrl)
    B0 = np.zeros((A0.shape[0], 4)); B0[:n] = P0.B @ ctrl.Dr; B0[n:] = ctrl.Br
    k = round(horizon / dt)
    x = np.zeros((ns, Acl.shape[1], 4)); x0 = np.zeros((A0.shape[0], 4))
    out = np.zeros((k, ns, 4)); nom = np.zeros((k, 4))
    Cp = P0.C
    idx_r = [v[0] for v in STEP_CHANNELS.values()]
    idx_y = [v[1] for v in STEP_CHANNELS.values()]
    for t in range(k):
        y = Cp @ x[:, :n]  # (ns, 9, 4)
        out[t] = y[:, idx_y, idx_r]
        nom[t] = (Cp @ x0[:n])[idx_y, idx_r]
        x = Acl @ x + Br
        x0 = A0 @ x0 + B0
    tt = np.arange(k) * dt
    res = {}
    for c, name in enumerate(STEP_CHANNELS):
        r = out[:, :, c]
        res[name] = (tt, np.min(r, axis=1), np.max(r, axis=1), nom[:, c])
    return res


# --------------------------------------------------------------------------- thesis 5.1

@dataclass(frozen=True)
class OpenLoopUncertainty:
    """Poles [1/s] of the inverted open loop (pseudo-command -> rate, resp. -> w), ideally 0
    (an integrator): ``nominal`` (controller model vs plant), ``one_sigma`` parameter -> pole
    with that parameter at +1 sigma, ``samples`` the Monte Carlo spread (``std``, ``min``, ``max``)
    per axis."""

    nominal: dict[str, float]
    one_sigma: dict[str, dict[str, float]]
    spread: dict[str, dict[str, float]]


_INV = {"roll": ("L_p", "L_d"), "pitch": ("M_q", "M_d"), "yaw": ("N_r", "N_d"), "w": ("Z_w", "Z_d")}


def _inv_pole(ctrl_vals: dict[str, float], plant_vals: dict[str, float], axis: str) -> float:
    damp, ctl = _INV[axis]
    # x' = a x + k d, d = (nu - a^ x)/k^  ->  x' = (a - k/k^ a^) x + (k/k^) nu
    return plant_vals[damp] - plant_vals[ctl] / ctrl_vals[ctl] * ctrl_vals[damp]


def inverted_open_loop(model: Model, plant: Model | None = None, samples: int = 1000,
                       seed: int = 0) -> OpenLoopUncertainty:
    """Thesis 5.1: how the sigmas move the pole of the inverted (integrator-like) open loop."""
    pl = plant or model
    cv, pv = model.values(), pl.values()
    nominal = {a: _inv_pole(cv, pv, a) for a in _INV}
    one = {}
    for a, names in _INV.items():
        one[a] = {k: _inv_pole(cv, pl.shifted({k: 1.0}).values(), a) for k in names}
    rng = np.random.default_rng(seed)
    draws = {a: [] for a in _INV}  # type: dict[str, list[float]]
    for _ in range(samples):
        v = pl.perturbed(rng).values()
        for a in _INV:
            draws[a].append(_inv_pole(cv, v, a))
    spread = {a: {"std": float(np.std(d)), "min": float(np.min(d)), "max": float(np.max(d))}
              for a, d in draws.items()} if samples else {}
    return OpenLoopUncertainty(nominal, one, spread)


assert set(AXES) == {"longitudinal", "lateral", "directional", "vertical"}
