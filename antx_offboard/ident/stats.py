"""Fit metrics and Cramér-Rao bounds shared by the frequency- and time-domain estimators.

- VAF = (1 - var(y - ŷ) / var(y)) 100 [%]
- NRMSE = ||y - ŷ|| / ||y - mean(y)||
- Cramér-Rao: cov(θ) = s² (JᵀJ)⁻¹, J the Jacobian of the residual vector at the optimum and
  s² = rᵀr / (n - p) the residual variance (the output-error information matrix with the noise
  covariance estimated from the residuals). Residuals that are not white (model-structure
  error, closed-loop drift) make that bound optimistic; ``colored=True`` applies the correction
  of Morelli & Klein ("Accuracy of aircraft parameter estimates from flight data with colored
  residuals", J. Guidance 1997): cov = M⁻¹ (Σ_τ R(τ) Σ_i J_iᵀ J_(i+τ)) M⁻¹, M = JᵀJ, R the residual
  autocorrelation, summed per residual sequence up to the lag where it has died out (Bartlett
  weights keep it positive definite). For white residuals it equals the plain bound.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["cramer_rao", "nrmse", "vaf_pct"]

#: longest residual-autocorrelation lag used by the colored-residual correction
MAX_LAG = 200


def vaf_pct(y: np.ndarray, yhat: np.ndarray) -> float:
    """Variance accounted for [%] (complex data: variances of the complex values)."""
    y, yhat = np.asarray(y), np.asarray(yhat)
    vy = float(np.var(y))
    if vy == 0.0:
        return float("nan")
    return float((1.0 - np.var(y - yhat) / vy) * 100.0)


def nrmse(y: np.ndarray, yhat: np.ndarray) -> float:
    """Normalized root-mean-square error ||y - ŷ|| / ||y - mean(y)|| (0 = perfect)."""
    y, yhat = np.asarray(y), np.asarray(yhat)
    den = float(np.linalg.norm(y - np.mean(y)))
    if den == 0.0:
        return float("nan")
    return float(np.linalg.norm(y - yhat) / den)


def _lag_of(r: np.ndarray) -> int:
    """Lag after which the residual autocorrelation is within its white-noise band."""
    n = len(r)
    if n < 8:
        return 0
    f = np.fft.rfft(r - r.mean(), 2 * n)
    ac = np.fft.irfft(np.abs(f) ** 2)[: min(MAX_LAG + 1, n // 4)]
    if ac[0] <= 0:
        return 0
    rho = ac / ac[0]
    small = np.flatnonzero(np.abs(rho[1:]) < 2.0 / np.sqrt(n))
    return int(small[0]) if small.size else len(rho) - 1


def _colored_middle(jac: np.ndarray, r: np.ndarray, segments: Sequence[np.ndarray]) -> np.ndarray:
    p = jac.shape[1]
    mid = np.zeros((p, p))
    for idx in segments:
        J, e = jac[idx], r[idx]
        n = len(e)
        L = _lag_of(e)
        mid += (e ** 2).sum() / n * (J.T @ J)
        for tau in range(1, L + 1):
            R = float(e[:-tau] @ e[tau:]) / n
            w = 1.0 - tau / (L + 1.0)
            C = J[:-tau].T @ J[tau:]
            mid += w * R * (C + C.T)
    return mid


def cramer_rao(jac: np.ndarray, residual: np.ndarray,
               segments: Sequence[np.ndarray] | None = None,
               colored: bool = True) -> tuple[np.ndarray, float]:
    """Standard deviations of the parameters from the Jacobian ``jac`` (n x p) of the residual
    vector ``residual`` (n) at the optimum. Returns (sigma (p), residual variance s²).

    ``segments``: index arrays of the residual sequences in which neighbours are correlated
    (one per output and real/imaginary part in the frequency domain; default the whole vector).
    A parameter the information matrix cannot resolve gets ``inf``.
    """
    jac = np.asarray(jac, dtype=float)
    r = np.asarray(residual, dtype=float)
    n, p = jac.shape
    s2 = float(r @ r) / max(n - p, 1)
    info = jac.T @ jac
    u, sv, vt = np.linalg.svd(info)
    ok = sv > 1e-12 * max(float(sv[0]), 1e-300)
    inv = (vt[ok].T / sv[ok]) @ u[:, ok].T
    if colored:
        segs = list(segments) if segments is not None else [np.arange(n)]
        mid = _colored_middle(jac, r, segs) * n / max(n - p, 1)
        cov = inv @ mid @ inv
        cov_white = inv * s2
        # never below the white-residual bound
        var = np.maximum(np.diag(cov), np.diag(cov_white))
    else:
        var = np.diag(inv * s2)
    sig = np.sqrt(np.clip(var, 0.0, None))
    if not np.all(ok):
        null = np.abs(vt[~ok])
        sig[np.any(null > 1e-6, axis=0)] = np.inf
    return sig, s2
