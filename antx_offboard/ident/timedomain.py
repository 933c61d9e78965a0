"""Time-domain output error for first-order axes (thesis 3.3: directional r, vertical w) and the
rate loop (first order plus delay, rate setpoint -> rate).

Model: x' = a x + b act, act the input u(t - d) + u_bias through the sampled actuator lag
(``freqdomain.input_dynamics``), y = x, from the free initial state x0. Simulated exactly for a
zero-order-held input: the plant is discretized exactly (ZOH of a first-order system, in
closed form), cascaded with the lag and run with scipy.signal.lfilter; the fractional delay is a linear
interpolation of the input. The output
error is minimized with scipy.optimize.least_squares; the Cramér-Rao bound comes from its
Jacobian (``stats.cramer_rao``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from .stats import cramer_rao

__all__ = ["TimeFit", "delayed", "fit_time", "simulate_first_order"]


def delayed(t: np.ndarray, u: np.ndarray, d: float) -> np.ndarray:
    """u(t - d) by linear interpolation, held at u[0] before the start [same unit as u]."""
    if d == 0.0:
        return u
    return np.interp(t - d, t, u, left=u[0], right=u[-1])


def simulate_first_order(t: np.ndarray, u: np.ndarray, Ts: float, a: float, b: float,
                         x0: float = 0.0, delay_s: float = 0.0, tau_act_s: float = 0.0,
                         u_bias: float = 0.0) -> np.ndarray:
    """Response of x' = a x + b act to the held input u + u_bias delayed by d, through the
    sampled actuator lag act_k = (1 - k) act_(k-1) + k u_(k-1) held over the sample
    (``freqdomain.input_dynamics``), plus the free response x0 exp(a t) of the plant state."""
    ud = delayed(t, u, delay_s) + u_bias
    # exact ZOH of b / (s - a): x_(k+1) = e^(a Ts) x_k + b (e^(a Ts) - 1) / a u_k
    phi = float(np.exp(a * Ts))
    gam = b * (phi - 1.0) / a if abs(a * Ts) > 1e-12 else b * Ts
    numd, dend = np.array([0.0, gam]), np.array([1.0, -phi])
    if tau_act_s > 0.0:
        k = 1.0 - np.exp(-Ts / tau_act_s)
        # L(z) = k z / (z - (1 - k)) = k / (1 - (1 - k) z^-1)
        numd = k * numd
        dend = np.polymul(dend, [1.0, -(1.0 - k)])
    y = signal.lfilter(numd, dend, ud)
    return y + x0 * np.exp(a * t)


@dataclass(frozen=True)
class TimeFit:
    theta: np.ndarray
    sigma: np.ndarray
    residual_var: float
    yhat: np.ndarray


def fit_time(y: np.ndarray, model_fn: Callable[[np.ndarray], np.ndarray], theta0: np.ndarray,
             scale: np.ndarray) -> TimeFit:
    """Least-squares output error ||y - model_fn(theta)||², Cramér-Rao sigmas."""

    def resid(x: np.ndarray) -> np.ndarray:
        return y - model_fn(x * scale)

    r = least_squares(resid, theta0 / scale, method="lm", xtol=1e-10, ftol=1e-10)
    sig, s2 = cramer_rao(-r.jac, r.fun)
    theta = r.x * scale
    return TimeFit(theta, sig * np.abs(scale), s2, model_fn(theta))
