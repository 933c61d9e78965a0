"""Structured singular value of the linear loop with real parametric uncertainty (thesis 5.3).

M-Delta form: every identified parameter of the plant with a sigma is theta_i = theta_i0 +
sigma_i delta_i, |delta_i| <= 1 is the sigma box. The continuous plant matrices [A B] depend on
delta through [dA_i dB_i] = d[A B]/d theta_i sigma_i (exact for the affine entries of the torque
stage; first order for 1/tau and the Y_d/L_d terms of the rates stage), factored by SVD as
U_i W_i' of rank r_i: delta_i repeated r_i times. Sampled like the plant: the perturbation
signal w = Delta z, z = W' [x; u], is held over the sample and enters through the ZOH input
matrix Gamma = int_0^dt e^(A s) ds. With the closed loop (Acl, Bw, Cz) the loop is
x[k+1] = (Acl + Bw Delta Cz) x and M(z) = Cz (zI - Acl)^-1 Bw.

Upper bound: SLICOT AB13MD (``slycot.ab13md``, Fan-Tits-Doyle D-G scaling) per frequency; it
takes real scalars 1x1 only, so a repeated delta counts as independent copies (still an upper
bound). Lower bounds, both valid for the same LFT:
- per frequency, the real eigenvalues lambda > 0 of M(e^jw) diag(v) over box vertices v:
  det(I - M diag(v)/lambda) = 0 with |delta| = 1/lambda;
- the destabilizing search: along vertex and axis directions d, the smallest alpha where
  Acl + alpha Bw diag(d) Cz gets a pole on the unit circle (scan + bisection); that pole's
  angle gives the frequency where mu >= 1/alpha.
mu < 1 over all frequencies: robustly stable over the whole sigma box;
``sigma_scale_limit`` = 1 / peak upper bound: the sigmas may be scaled by that much.
Delays (rate_loop delay_s) are not in Delta (not a rational parameter); the Monte Carlo draws them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import expm

from ..config import ControllerConfig
from ..model import Model
from .linear import (
    PlantSpec,
    _acl,
    _continuous,
    build_plant,
    frequency_grid,
    linearize_controller,
    make_controller,
    plant_spec,
)

__all__ = ["MuResult", "loop_mu", "mu_bounds", "uncertain_parameters"]


@dataclass(frozen=True)
class MuResult:
    """``omega`` [rad/s]; ``upper``/``lower`` mu bounds per frequency (lower 0 where none was
    found); ``peak_*``; ``params`` the uncertain parameters (with their repetition ``reps``);
    ``robust`` = peak upper < 1; ``sigma_scale_limit`` = 1 / peak upper. ``available`` False
    (with ``reason``) when there is nothing to compute: no sigmas, or the nominal loop unstable."""

    omega: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    peak_upper: float
    peak_lower: float
    peak_freq_rad_s: float
    peak_lower_freq_rad_s: float
    params: tuple[str, ...]
    reps: tuple[int, ...]
    available: bool = True
    reason: str = ""
    #: peak upper bound per axis block (roll, pitch, yaw, w; "all" if the axes couple)
    per_axis: dict[str, float] = field(default_factory=dict)

    @property
    def weakest_axis(self) -> str:
        return max(self.per_axis, key=self.per_axis.get) if self.per_axis else ""  # type: ignore[arg-type]

    @property
    def robust(self) -> bool:
        return self.available and self.peak_upper < 1.0

    @property
    def sigma_scale_limit(self) -> float:
        return 1.0 / self.peak_upper if self.available and self.peak_upper > 0 else math.inf


def uncertain_parameters(plant: Model, spec: PlantSpec) -> list[tuple[str, float, float]]:
    """(name, value, absolute sigma) of every plant parameter with a non-zero sigma that enters
    the loop (airframe; rate-loop tau per axis in the rates stage with a rate_loop)."""
    out = []
    for k, v in spec.values.items():
        p = plant._param(k)
        if p.sigma > 0.0:
            out.append((k, v, p.sigma))
    if spec.output == "rates" and spec.tau_s is not None and plant.rate_loop is not None:
        for i, ax in enumerate(("roll", "pitch", "yaw")):
            t = plant.rate_loop.axis(ax).tau_s
            if t.sigma > 0.0:
                out.append((f"tau_{ax}", spec.tau_s[i], t.sigma))
    return out


def _with(spec: PlantSpec, name: str, value: float) -> PlantSpec:
    if name.startswith("tau_"):
        i = ("roll", "pitch", "yaw").index(name[4:])
        tau = list(spec.tau_s or (0.0, 0.0, 0.0)); tau[i] = value
        return replace(spec, tau_s=tuple(tau))  # type: ignore[arg-type]
    vals = dict(spec.values); vals[name] = value
    return replace(spec, values=vals)


def mu_bounds(Mw: np.ndarray, reps: tuple[int, ...] | None = None, n_dirs: int = 256,
              seed: int = 0, max_calls: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Upper and per-frequency lower (vertex real-eigenvalue) bounds of real mu for
    M (nw, n, n) with n real scalar uncertainties. Upper: AB13MD (mixed real/complex) where it
    can decide the peak, elsewhere the D-scaled norm min_D sigma_max(D M D^-1) (Osborne
    scaling), also an upper bound; the peak of the curve is AB13MD's."""
    from slycot import ab13md

    nw = Mw.shape[0]
    # a delta whose row or column of M is zero closes no loop: drop it (AB13MD stalls on them)
    big = max(float(np.max(np.abs(Mw))), 1e-300)
    act = (np.max(np.abs(Mw), axis=(0, 2)) > 1e-12 * big) & (np.max(np.abs(Mw), axis=(0, 1)) > 1e-12 * big)
    if not np.any(act):
        return np.zeros(nw), np.zeros(nw)
    Mw = Mw[:, act][:, :, act]
    n = Mw.shape[1]
    nblock = np.ones(n, dtype=int)
    itype = np.ones(n, dtype=int)
    cheap = _scaled_norm(Mw)  # valid upper bound (complex mu >= real mu), vectorized
    up = cheap.copy()
    if n == 1:  # AB13MD returns 0 for a real scalar; real mu of z is |z| if z is real
        z0 = Mw[:, 0, 0]
        up = np.where(np.abs(z0.imag) <= 1e-9 * np.maximum(np.abs(z0), 1e-300), np.abs(z0), 0.0)
    else:
        # AB13MD (tens of ms each) only where it can raise the peak: frequencies in decreasing
        # order of the cheap bound, stop once the cheap bound is below the best AB13MD value
        best = 0.0
        if max_calls is None:
            max_calls = nw if n <= 4 else 60
        for done, k in enumerate(np.argsort(-cheap)):
            if cheap[k] <= best or done >= max_calls:
                break
            try:
                # (no warm start: AB13MD with the previous x can stall for minutes here)
                bound = float(ab13md(np.asarray(Mw[k], complex), nblock, itype)[0])
            except Exception:  # noqa: BLE001 - keep the cheap bound
                bound = float(cheap[k])
            up[k] = min(bound, cheap[k])
            best = max(best, up[k])
    V = _directions(n, n_dirs, seed)  # (nd, n)
    lam = np.linalg.eigvals(Mw[:, None, :, :] * V[None, :, None, :])  # M diag(v): scale columns
    real = (np.abs(lam.imag) <= 1e-7 * np.maximum(np.abs(lam), 1e-300)) & (lam.real > 0)
    lo = np.where(real, lam.real, 0.0).reshape(nw, -1).max(axis=1)
    return up, lo


def _scaled_norm(Mw: np.ndarray, iters: int = 12) -> np.ndarray:
    """sigma_max(D M D^-1) per frequency with D from Osborne balancing of |M| (vectorized)."""
    A = np.abs(Mw) + 1e-300
    d = np.ones(Mw.shape[:2])
    for _ in range(iters):
        B = A * d[:, :, None] / d[:, None, :]
        r = np.sqrt(np.sum(B**2, axis=2) - np.einsum("kii->ki", B) ** 2 + 1e-300)
        c = np.sqrt(np.sum(B**2, axis=1) - np.einsum("kii->ki", B) ** 2 + 1e-300)
        d = d * np.sqrt(c / r)
    S = Mw * d[:, :, None] / d[:, None, :]
    return np.linalg.svd(S, compute_uv=False)[:, 0]


def _directions(n: int, count: int, seed: int) -> np.ndarray:
    if 2**n <= count:
        idx = np.arange(2**n)[:, None]
        return np.where((idx >> np.arange(n)) & 1, 1.0, -1.0)
    rng = np.random.default_rng(seed)
    verts = rng.choice([-1.0, 1.0], size=(count, n))
    axes = np.vstack([np.eye(n), -np.eye(n)])
    return np.vstack([verts, axes])


def loop_mu(
    model: Model,
    config: ControllerConfig,
    plant: Model | None = None,
    output: str | None = None,
    rate_hz: float | None = None,
    omega: np.ndarray | None = None,
    rates_stage: str | None = None,
    n_dirs: int = 32,
    seed: int = 0,
) -> MuResult:
    """mu of the loop (controller inverting ``model``, flying ``plant``) over the plant's sigma box."""
    stage = output or config.output
    if getattr(config, "law", "ndi") == "baseline":
        stage = "rates"
    dt = 1.0 / float(rate_hz or config.rate_hz)
    pl = plant or model
    w = np.sort(omega) if omega is not None else frequency_grid(dt, n=150)
    spec = plant_spec(pl, stage)
    params = uncertain_parameters(pl, spec)
    if not params:
        return _na(w, "the plant model has no sigmas: nothing to vary")
    ctrl = linearize_controller(make_controller(config, model, stage, rates_stage), dt)
    P = build_plant(spec, dt)
    Acl = _acl(P.A, P.B, P.C, ctrl)
    if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1.0 - 1e-9:
        return _na(w, "the nominal loop is unstable: mu is not defined")
    Ac, Bc = _continuous(spec)
    nc = Ac.shape[0]
    AB0 = np.hstack([Ac, Bc])
    Us, Ws, reps, used = [], [], [], []
    for name, val, sig in params:
        h = 1e-6 * max(abs(val), sig)
        Ap, Bp_ = _continuous(_with(spec, name, val + h))
        Am, Bm = _continuous(_with(spec, name, val - h))
        dAB = (np.hstack([Ap, Bp_]) - np.hstack([Am, Bm])) / (2 * h) * sig
        u, s, vt = np.linalg.svd(dAB)
        r = int(np.sum(s > 1e-9 * max(1.0, float(np.max(np.abs(AB0))))))
        if r == 0:  # no effect on this plant (e.g. N_r behind a rate_loop): not in Delta
            continue
        Us.append(u[:, :r] * s[:r]); Ws.append(vt[:r]); reps.append(r); used.append(name)
    if not used:
        return _na(w, "no parameter with a sigma acts on this loop")
    U = np.hstack(Us)  # (nc, R)
    W = np.vstack(Ws)  # (R, nc + 4)
    # ZOH input matrix Gamma of the continuous part
    Mx = np.zeros((2 * nc, 2 * nc)); Mx[:nc, :nc] = Ac * dt; Mx[:nc, nc:] = np.eye(nc) * dt
    Gam = expm(Mx)[:nc, nc:]
    n_all = Acl.shape[0]
    Bw = np.zeros((n_all, U.shape[1])); Bw[:nc] = Gam @ U
    E = P.E  # applied inputs = E @ delay-line states
    Cz = np.zeros((W.shape[0], n_all))
    Cz[:, :nc] = W[:, :nc]
    Cz[:, nc:P.A.shape[0]] = W[:, nc:] @ E
    z = np.exp(1j * w * dt)
    Mw = Cz @ np.linalg.solve(z[:, None, None] * np.eye(n_all) - Acl, np.broadcast_to(Bw, (len(z),) + Bw.shape))
    names = tuple(used)
    # per-axis blocks: at hover the axes decouple, M is block diagonal and mu = max over blocks
    cols = np.cumsum([0] + reps)
    groups: dict[str, list[int]] = {}
    for i, nm in enumerate(names):
        groups.setdefault(_AXIS_OF.get(nm, "coupled"), []).append(i)
    sel = {g: np.concatenate([np.arange(cols[i], cols[i + 1]) for i in ix]) for g, ix in groups.items()}
    mask = np.zeros((Mw.shape[1], Mw.shape[1]), bool)
    for ix in sel.values():
        mask[np.ix_(ix, ix)] = True
    off = float(np.max(np.abs(np.where(mask, 0.0, Mw))))
    if off > 1e-6 * float(np.max(np.abs(Mw))):
        sel = {"all": np.arange(Mw.shape[1])}
        groups = {"all": list(range(len(names)))}
    up = np.zeros(len(w)); lo = np.zeros(len(w))
    per_axis: dict[str, float] = {}
    best = (0.0, math.nan)
    extra: list[tuple[float, float]] = []
    for g, ix in sel.items():
        u_g, l_g = mu_bounds(Mw[:, ix][:, :, ix], None, n_dirs, seed)
        per_axis[g] = float(np.max(u_g))
        up = np.maximum(up, u_g); lo = np.maximum(lo, l_g)
        # destabilizing search along this block's directions
        D = _directions(len(groups[g]), n_dirs, seed)
        Dfull = np.zeros((D.shape[0], Mw.shape[1]))
        Dfull[:, ix] = np.repeat(D, [reps[i] for i in groups[g]], axis=1)
        pk = float(np.max(u_g))
        if pk <= 0.0:
            continue
        alphas, thetas = _destabilize(Acl, Bw, Cz, Dfull, 1.0 / pk)
        if np.any(np.isfinite(alphas)):
            j = int(np.argmin(alphas))
            cand, f = 1.0 / alphas[j], abs(thetas[j]) / dt
            extra.append((f, cand, g))
            if cand > best[0]:
                best = (cand, f)
    # real mu peaks are narrow: evaluate the bounds at the destabilizing frequencies too
    for f, cand, g in extra:
        zf = np.exp(1j * f * dt)
        Mf = Cz @ np.linalg.solve(zf * np.eye(n_all) - Acl, Bw)
        ug = {h: float(mu_bounds(Mf[None][:, ix][:, :, ix], None, 8, seed)[0][0])
              for h, ix in sel.items()}
        uf = max(ug.values())
        per_axis[g] = max(per_axis[g], ug[g], cand)
        k = int(np.searchsorted(w, f))
        w = np.insert(w, k, f); up = np.insert(up, k, max(uf, cand)); lo = np.insert(lo, k, cand)
    peak_up = float(np.max(up))
    peak_lo = max(float(np.max(lo)), best[0])
    lo_freq = best[1] if best[0] >= float(np.max(lo)) else float(w[int(np.argmax(lo))])
    return MuResult(w, up, lo, peak_up, min(peak_lo, peak_up), float(w[int(np.argmax(up))]),
                    lo_freq, names, tuple(reps), per_axis=per_axis)


#: parameter -> channel of its axis (the block of M it belongs to)
_AXIS_OF = {**{k: "pitch" for k in ("X_u", "X_q", "X_d", "M_u", "M_q", "M_d", "tau_pitch")},
            **{k: "roll" for k in ("Y_v", "Y_p", "Y_d", "L_v", "L_p", "L_d", "tau_roll")},
            **{k: "yaw" for k in ("N_r", "N_d", "tau_yaw")},
            **{k: "w" for k in ("Z_w", "Z_d")}}


def _destabilize(Acl: np.ndarray, Bw: np.ndarray, Cz: np.ndarray, D: np.ndarray, a0: float,
                 span: float = 30.0, n_scan: int = 12, n_bis: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """Smallest alpha in [a0/4, a0*span] with a unit-circle pole of Acl + alpha Bw diag(d) Cz,
    per direction d (rows of D); inf where none. Also the angle of that pole [rad]."""
    nd = D.shape[0]
    BD = Bw[None, :, :] * D[:, None, :]  # Bw diag(d)
    BDC = BD @ Cz  # (nd, n, n)

    def rho(a: np.ndarray) -> np.ndarray:
        return np.max(np.abs(np.linalg.eigvals(Acl[None] + a[:, None, None] * BDC)), axis=1)

    grid = np.geomspace(a0 * 0.999, a0 * span, n_scan)  # alpha >= 1/mu_upper: none below
    lo = np.zeros(nd); hi = np.full(nd, np.inf)
    found = np.zeros(nd, bool)
    prev = np.zeros(nd)
    for a in grid:
        r = rho(np.full(nd, a))
        new = (~found) & (r >= 1.0)
        hi[new] = a; lo[new] = prev[new]; found |= new
        prev = np.where(found, prev, a)
    if not np.any(found):
        return np.full(nd, np.inf), np.zeros(nd)
    idx = np.nonzero(found)[0]
    l, h = lo[idx], hi[idx]
    for _ in range(n_bis):
        m = 0.5 * (l + h)
        r = rho_sub(Acl, BDC[idx], m)
        up = r >= 1.0
        h = np.where(up, m, h); l = np.where(up, l, m)
    lam = np.linalg.eigvals(Acl[None] + h[:, None, None] * BDC[idx])
    th = np.angle(lam[np.arange(len(idx)), np.argmax(np.abs(lam), axis=1)])
    alphas = np.full(nd, np.inf); thetas = np.zeros(nd)
    alphas[idx] = h; thetas[idx] = th
    return alphas, thetas


def rho_sub(Acl: np.ndarray, BDC: np.ndarray, a: np.ndarray) -> np.ndarray:
    return np.max(np.abs(np.linalg.eigvals(Acl[None] + a[:, None, None] * BDC)), axis=1)


def _na(w: np.ndarray, why: str) -> MuResult:
    z = np.zeros_like(w)
    return MuResult(w, z, z, math.nan, math.nan, math.nan, math.nan, (), (), False, why)
