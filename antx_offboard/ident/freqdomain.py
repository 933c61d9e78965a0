"""Frequency-domain output error for the longitudinal and lateral 3-state models (thesis 3.1-3.2).

The finite Fourier transforms of input and outputs over the excitation window are taken at the
DFT frequencies k/T inside the band (numpy rfft: bins 1/T apart are uncorrelated for white
noise, which keeps the Cramér-Rao bound honest). The model frequency response of the thesis
structure (``antx_offboard.model.statespace``), sampled exactly for the held input, times the
input dynamics (delay, actuator lag: ``input_dynamics``) predicts Y(f) = H(f) U(f); the
complex output error is
weighted per output by the inverse of its residual standard deviation and minimized with
scipy.optimize.least_squares (two passes: magnitude-normalized, then noise-weighted). Bins where
the squared coherence of the measured response (Welch, scipy.signal.coherence) is below the
threshold are left out, per output.

Written by hand because no library does grey-box frequency-domain output error (Morelli & Klein,
*Aircraft System Identification*, 2nd ed., ch. 7).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from ..errors import AntxError
from .stats import cramer_rao

__all__ = ["FreqData", "IdentError", "excited_band", "fit_frequency", "fourier_data",
           "frequency_response", "input_dynamics", "model_and_transient", "sampled_system",
           "zoh"]


class IdentError(AntxError):
    """The data cannot be identified as asked (no excitation, window too short, ...)."""


@dataclass(frozen=True)
class FreqData:
    """Fourier transforms over the band at the DFT bins, and spectral estimates for coherence."""

    f_hz: np.ndarray
    U: np.ndarray  #: complex (F,)
    Y: Mapping[str, np.ndarray]  #: complex (F,) per output
    coherence: Mapping[str, np.ndarray]  #: squared coherence at f_hz
    H_measured: Mapping[str, np.ndarray]  #: Welch estimate Puy/Puu at f_hz
    band_hz: tuple[float, float]


def _welch_nperseg(n: int, Ts: float) -> int:
    # ~0.1 Hz resolution, at least 4 segments of the window
    return int(max(16, min(n // 4, round(10.0 / Ts))))


def excited_band(u: np.ndarray, Ts: float, floor_db: float = -20.0) -> tuple[float, float]:
    """Band where the input auto-spectrum is within ``floor_db`` of its peak [Hz]."""
    f, puu = signal.welch(u, fs=1.0 / Ts, nperseg=_welch_nperseg(len(u), Ts))
    keep = (f > 0) & (f <= 0.4 / Ts)
    if not np.any(keep) or not np.any(puu[keep] > 0):
        raise IdentError("the input has no excitation (flat zero)")
    f, puu = f[keep], puu[keep]
    ok = np.flatnonzero(puu >= puu.max() * 10 ** (floor_db / 10.0))
    return float(f[ok[0]]), float(f[ok[-1]])


def fourier_data(t: np.ndarray, u: np.ndarray, y: Mapping[str, np.ndarray], Ts: float,
                 band_hz: tuple[float, float]) -> FreqData:
    """Fourier transforms (rfft x Ts, the continuous-time transform approximation) at the
    DFT bins inside ``band_hz``, with Welch coherence and frequency response estimates."""
    n = len(u)
    fs = 1.0 / Ts
    f_all = np.fft.rfftfreq(n, Ts)
    sel = (f_all >= band_hz[0]) & (f_all <= band_hz[1]) & (f_all > 0)
    if np.count_nonzero(sel) < 8:
        raise IdentError(
            f"window of {n * Ts:.1f} s gives {np.count_nonzero(sel)} frequencies in "
            f"{band_hz[0]:g}-{band_hz[1]:g} Hz (need >= 8): window too short or band too narrow")
    U = np.fft.rfft(u)[sel] * Ts
    Y = {k: np.fft.rfft(v)[sel] * Ts for k, v in y.items()}
    f = f_all[sel]
    nps = _welch_nperseg(n, Ts)
    fw, puu = signal.welch(u, fs=fs, nperseg=nps)
    coh, hm = {}, {}
    for k, v in y.items():
        _, c = signal.coherence(u, v, fs=fs, nperseg=nps)
        _, puy = signal.csd(u, v, fs=fs, nperseg=nps)
        coh[k] = np.interp(f, fw, np.nan_to_num(c))
        with np.errstate(divide="ignore", invalid="ignore"):
            h = puy / puu
        hm[k] = np.interp(f, fw, h.real) + 1j * np.interp(f, fw, h.imag)
    return FreqData(f, U, Y, coh, hm, (float(f[0]), float(f[-1])))


def _expm_small(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring with an order-16 Taylor
    polynomial (error < 1e-16 relative once scaled to norm <= 0.5). By hand instead of
    scipy.linalg.expm only for speed: for these 3x3-5x5 matrices, called hundreds of times per
    fit, expm's BLAS calls cost ~10 ms each on a loaded multi-threaded OpenBLAS (0.02 ms
    here); ``tests/test_ident_core.py`` checks it against expm."""
    norm = float(np.max(np.sum(np.abs(M), axis=1)))
    sq = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M / (2.0 ** sq)
    n = M.shape[0]
    E = np.eye(n)
    for k in range(16, 0, -1):  # Horner: I + X/1 (I + X/2 (I + ...))
        E = np.eye(n) + (X @ E) / k
    for _ in range(sq):
        E = E @ E
    return E


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization (Phi, Gamma) by one matrix exponential."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = _expm_small(M * Ts)
    return E[:n, :n], E[:n, n:]


def input_dynamics(f_hz: np.ndarray, Ts: float, delay_s: float = 0.0,
                   tau_act_s: float = 0.0) -> np.ndarray:
    """Frequency response of the input path: exp(-j w d) times the sampled actuator lag
    L(z) = k z / (z - (1 - k)), k = 1 - exp(-Ts / tau): the lag updated once per sample and its
    new value held over the sample (as a digital motor model or the bundled emulator does; for
    a continuous lag it is Ts/2 early, which the delay absorbs)."""
    w = 2 * np.pi * np.asarray(f_hz)
    G = np.exp(-1j * w * delay_s)
    if tau_act_s > 0.0:
        k = 1.0 - np.exp(-Ts / tau_act_s)
        z = np.exp(1j * w * Ts)
        G = G * k * z / (z - (1.0 - k))
    return G


def sampled_system(A: np.ndarray, B: np.ndarray, Ts: float,
                   tau_act_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(F, G) of x_(k+1) = F x_k + G u_k: the plant (A, B) discretized exactly for the held
    input, with the sampled actuator lag as an extra last state unless ``tau_act_s`` is None
    (a_(k+1) = (1 - k) a_k + k u_k drives the plant over the next sample; k = 1 for
    tau <= 0, no lag)."""
    n = A.shape[0]
    Phi, Gam = zoh(A, B.reshape(n, -1), Ts)
    Gam = Gam[:, 0]
    if tau_act_s is None:
        return Phi, Gam.reshape(n, 1)
    k = 1.0 - np.exp(-Ts / tau_act_s) if tau_act_s > 0.0 else 1.0
    F = np.zeros((n + 1, n + 1))
    F[:n, :n], F[:n, n], F[n, n] = Phi, Gam * (1.0 - k), 1.0 - k
    G = np.concatenate([Gam * k, [k]]).reshape(n + 1, 1)
    return F, G


def _solve(A: np.ndarray, B: np.ndarray, f_hz: np.ndarray, Ts: float,
           tau_act_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    F, G = sampled_system(A, B, Ts, tau_act_s)
    m = F.shape[0]
    z = np.exp(2j * np.pi * np.asarray(f_hz) * Ts)
    M = z[:, None, None] * np.eye(m)[None] - F[None]
    rhs = np.concatenate([G, np.eye(m)], axis=1).astype(complex)
    X = np.linalg.solve(M, np.broadcast_to(rhs[None], (len(z), m, m + 1)))
    return X, z


def frequency_response(A: np.ndarray, B: np.ndarray, rows: Sequence[int], f_hz: np.ndarray,
                       Ts: float, delay_s: float = 0.0, tau_act_s: float | None = None
                       ) -> np.ndarray:
    """Model response (F, len(rows)) of the sampled system (``sampled_system``) at
    z = exp(j w Ts), times exp(-j w delay). (The measured input is the command held over each
    control period.)"""
    X, _ = _solve(A, B, f_hz, Ts, tau_act_s)
    G = np.exp(-2j * np.pi * np.asarray(f_hz) * delay_s)
    return X[:, list(rows), 0] * G[:, None]


def model_and_transient(A: np.ndarray, B: np.ndarray, rows: Sequence[int], f_hz: np.ndarray,
                        Ts: float, delay_s: float = 0.0, tau_act_s: float | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """``frequency_response`` and the transient term of a finite record: the DFT of
    x_(k+1) = F x_k + G u_k over N samples is X = (zI - F)^-1 (G U + z (x_0 - x_N)) at the
    DFT bins (Pintelon & Schoukens, *System Identification: a Frequency Domain Approach*,
    ch. 6), so the output gets T (x_0 - x_N) Ts with T = C (zI - F)^-1 z: (F, len(rows), m)."""
    X, z = _solve(A, B, f_hz, Ts, tau_act_s)
    G = np.exp(-2j * np.pi * np.asarray(f_hz) * delay_s)
    H = X[:, list(rows), 0] * G[:, None]
    T = X[:, list(rows), 1:] * (z * Ts)[:, None, None]
    return H, T


@dataclass(frozen=True)
class FreqFit:
    theta: np.ndarray  #: all free parameters, physical units
    sigma: np.ndarray
    residual_var: float
    yhat: dict[str, np.ndarray]  #: model Y at the bins (complex)
    used: dict[str, np.ndarray]
    sigma_out: dict[str, float]


#: width of the running mean that estimates the residual spectrum [Hz]
SMOOTH_HZ = 0.5


def _local_sigma(E: np.ndarray, mask: np.ndarray, f_hz: np.ndarray,
                 floor: np.ndarray) -> np.ndarray:
    """(F, n_out) residual standard deviation around each frequency (used bins only)."""
    df = float(f_hz[1] - f_hz[0]) if len(f_hz) > 1 else 1.0
    half = max(1, int(round(0.5 * SMOOTH_HZ / df)))
    ker = np.ones(2 * half + 1)
    out = np.empty(E.shape)
    for j in range(E.shape[1]):
        p = np.where(mask[:, j], np.abs(E[:, j]) ** 2, 0.0)
        n = np.convolve(mask[:, j].astype(float), ker, mode="same")
        s = np.convolve(p, ker, mode="same")
        with np.errstate(invalid="ignore", divide="ignore"):
            v = np.where(n > 0, s / n, floor[j] ** 2)
        out[:, j] = np.sqrt(np.maximum(v, 1e-6 * floor[j] ** 2))
    return out


def fit_frequency(fd: FreqData, outputs: Sequence[str],
                  model_fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                  theta0: np.ndarray, scale: np.ndarray, coherence_min: float = 0.6) -> FreqFit:
    """Weighted complex output error. ``model_fn(theta) -> (H, T)``: H (F, n_out) the model
    response, T (F, n_out, m) the transient term whose m coefficients (x_0 - x_N) are
    estimated with the parameters (nuisance; their sigmas are dropped)."""
    used = {k: fd.coherence[k] >= coherence_min for k in outputs}
    for k in outputs:
        if np.count_nonzero(used[k]) < 4:
            raise IdentError(
                f"output {k}: coherence >= {coherence_min:g} at only {np.count_nonzero(used[k])} "
                f"frequencies in {fd.band_hz[0]:.2f}-{fd.band_hz[1]:.2f} Hz: not excited")
    Ymat = np.column_stack([fd.Y[k] for k in outputs])
    mask = np.column_stack([used[k] for k in outputs])
    w = np.array([1.0 / max(np.sqrt(np.mean(np.abs(fd.Y[k][used[k]]) ** 2)), 1e-300)
                  for k in outputs])
    p = len(theta0)
    m = model_fn(theta0)[1].shape[2]

    def predict(x: np.ndarray) -> np.ndarray:
        H, T = model_fn(x[:p] * scale)
        return H * fd.U[:, None] + T @ (x[p:] * 1e-2)

    def stack(E: np.ndarray, w: np.ndarray) -> np.ndarray:
        e = (E * (w if w.ndim == 2 else w[None, :]))[mask]
        return np.concatenate([e.real, e.imag])

    def resid(x: np.ndarray, w: np.ndarray) -> np.ndarray:
        return stack(Ymat - predict(x), w)

    def jac(x: np.ndarray, w: np.ndarray) -> np.ndarray:
        # forward differences on the model parameters; the transient coefficients enter
        # linearly, their columns are exact (and cost no model evaluation)
        H, T = model_fn(x[:p] * scale)
        r0 = stack(Ymat - H * fd.U[:, None] - T @ (x[p:] * 1e-2), w)
        J = np.empty((len(r0), p + m))
        for i in range(p):
            h = 1.5e-8 * max(1.0, abs(x[i]))
            xi = x.copy()
            xi[i] += h
            J[:, i] = (resid(xi, w) - r0) / h
        for i in range(m):
            J[:, p + i] = -stack(T[:, :, i] * 1e-2, w)
        return J

    x0 = np.concatenate([theta0 / scale, np.zeros(m)])
    r1 = least_squares(resid, x0, jac=jac, args=(w,), method="lm", x_scale="jac", xtol=1e-6,
                       ftol=1e-6)
    # second pass: weights = 1 / residual standard deviation per output, as a function of
    # frequency (running mean of |E|^2 over SMOOTH_HZ: the noise spectrum is not flat)
    E = Ymat - predict(r1.x)
    sig_out = np.array([max(np.sqrt(np.mean(np.abs(E[mask[:, j], j]) ** 2)), 1e-300)
                        for j in range(len(outputs))])
    w2 = 1.0 / _local_sigma(E, mask, fd.f_hz, sig_out)
    r2 = least_squares(resid, r1.x, jac=jac, args=(w2,), method="lm", x_scale="jac",
                       xtol=1e-10, ftol=1e-10)
    # residual sequences in frequency order: per output, real and imaginary parts
    cols = np.broadcast_to(np.arange(len(outputs))[None, :], mask.shape)[mask]
    nm = len(cols)
    segs = [np.flatnonzero(cols == j) + off for off in (0, nm) for j in range(len(outputs))]
    sig_x, s2 = cramer_rao(r2.jac, r2.fun, segs)
    theta = r2.x[:p] * scale
    Yh = predict(r2.x)
    yhat = {k: Yh[:, j] for j, k in enumerate(outputs)}
    return FreqFit(theta, sig_x[:p] * np.abs(scale), s2, yhat, used,
                   {k: float(sig_out[j]) for j, k in enumerate(outputs)})
