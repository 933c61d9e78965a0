"""Fit metrics and Cramér-Rao bounds shared by the frequency- and time-domain estimators.

- VAF = (1 - var(y - ŷ) / var(y)) 100 [%]
- NRMSE = ||y - ŷ|| / ||y - mean(y)||
- Cramér-Rao: cov(θ) = s² (JᵀJ)⁻¹ with J the Jacobian of the (weighted) residual vector at the
  optimum and s² = rᵀr / (n - p) the residual variance (Morelli & Klein, *Aircraft System
  Identification*, ch. 6; the output-error information matrix with the noise covariance
  estimated from the residuals).
"""

from __future__ import annotations

import numpy as np

__all__ = ["cramer_rao", "nrmse", "vaf_pct"]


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


def cramer_rao(jac: np.ndarray, residual: np.ndarray) -> tuple[np.ndarray, float]:
    """Standard deviations of the parameters from the Jacobian ``jac`` (n x p) of the residual
    vector ``residual`` (n) at the optimum. Returns (sigma (p), residual variance s²).

    A rank-deficient information matrix gives ``inf`` for the parameters it cannot resolve.
    """
    jac = np.asarray(jac, dtype=float)
    r = np.asarray(residual, dtype=float)
    n, p = jac.shape
    s2 = float(r @ r) / max(n - p, 1)
    info = jac.T @ jac
    try:
        cov = np.linalg.inv(info) * s2
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        if not np.all(np.isfinite(sig)) or np.linalg.cond(info) > 1e14:
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(info) * s2
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        null = np.abs(np.linalg.svd(info)[2][np.linalg.svd(info)[1] < 1e-12 * np.max(info)])
        if null.size:
            sig[np.any(null > 1e-6, axis=0)] = np.inf
    return sig, s2
