"""Design of the NDI rates stage on PX4's closed rate loop (first order + delay). Pure.

The rates stage drives PX4's closed body-rate loop, per axis p(s)/p_sp(s) = exp(-d s)/(tau s + 1)
(``Model.rate_loop``). Thesis eq. 6 applied to p' = (p_sp - p)/tau gives p_sp = p + tau nu, with
nu the angular-acceleration pseudo-command of the Table 5 PID. The rate ``p`` in it is an
estimate blended from the measurement and the rate the loop has been commanded to reach::

    p_sp = (1 - alpha) p_cmd + alpha p_meas + tau nu,      p_cmd = int(nu) dt

``p_cmd`` is the first-order model's prediction of the rate (with a matched model and no delay,
p = p_cmd at all times), so alpha = 0 is eq. 6 with the predicted rate and alpha = 1 with the
measured one. With a matched model and no delay, both give phi'' = nu exactly: the closed loop
holds the Table 5 roots (s + 2)(s^2 + 18 s + 100) (plus the stable estimator pole
-(1 - alpha)/tau when alpha < 1). They differ in robustness, loop broken at the plant input
(rate setpoint), python-control, FOPDT with 3rd-order Pade:

==========================  =================  ==================  =====================
rate loop (tau, delay)      alpha = 1 (meas.)  alpha = 0 (pred.)   ideal stage (old)
==========================  =================  ==================  =====================
ANT-X  0.020 s, 0.008 s     PM 30, GM 3.8 dB   PM 62, GM 19.6 dB   PM 40, GM 15 dB
sih    0.11 s, 0.03 s       PM 57, GM 13 dB    PM 36, GM 7.5 dB    PM -16 (unstable)
sih    0.15 s, 0.03 s       PM 53, GM 11 dB    PM 36, GM 7.5 dB    PM -22 (unstable)
sih    0.20 s, 0.04 s       PM 40, GM 7.6 dB   PM 24, GM 4.6 dB    PM -33 (unstable)
==========================  =================  ==================  =====================

On a fast loop (tau kd < 1) the measured rate enters the setpoint with the positive gain
1 - tau kd (eq. 6 cancels PX4's strong rate damping 1/tau and puts back the weaker kd): small gain
margin. On a slow loop the measured rate is negative feedback (1 - tau kd < 0) and the predicted
one only adds the delay to a Table 5 crossover near 21 rad/s. So alpha is a design choice made
per axis from the model: :func:`design_axis` searches alpha in {0, 0.2, ..., 1} with the
high-frequency rate feedback |tau kd - alpha| <= 1 (``HF_GAIN_MAX``: the fit is blind above the
rate loop's bandwidth) and, for the delay, a bandwidth limit k (the error polynomial's roots
scaled by k: kd k, kp k^2, ki k^3; yaw rate PI kp k, ki k^2) from 1 down to 0.05, and keeps the largest k at which some alpha gives
PM >= 45 deg and GM >= 6 dB at the model's nominal rate loop and at its 1-sigma corners (tau
+- sigma, delay + sigma); among those alphas, the one with the largest phase margin. The
margins are computed here on a frequency grid with the exact delay (tests recompute them with
python-control and a Pade delay). ``kind="yaw"`` (the yaw-rate PI 45/625 on the yaw-angle P)
is kept for analysis; the rates stage flies yaw without that PI (ndi.py module docstring).

Hand-written (no library call): a few hundred complex evaluations at start-up, no numpy in the
control package.
"""

from __future__ import annotations

import math
from cmath import exp as cexp
from dataclasses import dataclass
from functools import lru_cache

__all__ = [
    "GM_MIN_DB",
    "IDEAL_PM_MIN_DEG",
    "PM_MIN_DEG",
    "RateAxisDesign",
    "design_axis",
    "ideal_margins",
    "loop_gain",
    "margins",
]

#: Design targets of the rates stage [deg], [dB].
PM_MIN_DEG = 45.0
GM_MIN_DB = 6.0
#: Bound on the high-frequency gain |K(inf)| = |tau kd - alpha| (yaw: |tau kp - alpha|) from the
#: measured rate to the rate setpoint: the FOPDT fit says nothing above the rate loop's bandwidth
#: (the ANT-X yaw loop, fitted tau 0.093 s, hides a 48 rad/s resonance of PX4's P loop and the
#: 30 ms actuator), so the inversion may not feed the measured rate back harder than PX4's own
#: loop does (unity).
HF_GAIN_MAX = 1.0

_ALPHAS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
_SCALES = tuple(round(1.0 - 0.05 * i, 2) for i in range(20))  # 1.0 .. 0.05
_W = tuple(10 ** (-1.0 + 4.0 * i / 599) for i in range(600))  # 0.1 .. 1000 rad/s


@dataclass(frozen=True)
class RateAxisDesign:
    """One axis of the rates-stage design.

    ``tau_s``, ``delay_s``: the model's rate loop; ``alpha``: weight of the measured rate in
    eq. 6 (1 - alpha on the predicted one); ``scale``: bandwidth limit k (1 = Table 5);
    ``pm_deg``, ``gm_db``: worst margins over the nominal loop and its 1-sigma corners;
    ``met``: the targets were met.
    """

    tau_s: float
    delay_s: float
    alpha: float
    scale: float
    pm_deg: float
    gm_db: float
    met: bool


def loop_gain(
    w: float,
    kind: str,
    gains: tuple[float, ...],
    alpha: float,
    tau_model: float,
    tau_true: float,
    delay_true: float,
    k_psi: float = 0.0,
) -> complex:
    """L(jw) of the rates stage at hover, loop broken at the rate setpoint (negative feedback).

    ``kind`` "attitude": ``gains`` = (kp, ki, kd) of the Euler-angle PID (already scaled);
    "yaw": ``gains`` = (kp, ki) of the yaw-rate PI on the yaw-angle P ``k_psi``.
    Controller p_sp = -K(s) p with K = ((1 - alpha)/s + tau_model) N(s) - alpha, N the
    rate -> nu transfer; plant exp(-d s)/(tau s + 1).
    """
    s = 1j * w
    if kind == "attitude":
        kp, ki, kd = gains
        n = (kd * s * s + kp * s + ki) / (s * s)
    else:
        kp, ki = gains[0], gains[1]
        n = k_psi + (kp + ki / s) * (s + k_psi) / s
    k = ((1.0 - alpha) / s + tau_model) * n - alpha
    return k * cexp(-s * delay_true) / (tau_true * s + 1.0)


def margins(values: list[complex], w: tuple[float, ...] = _W) -> tuple[float, float]:
    """(phase margin [deg], gain margin [dB]) of a sampled L(jw), by interpolation.

    PM: the smallest over all unity-gain crossings; GM: the smallest -20 log10 |L| over the
    -180 deg phase crossings where |L| < 1 (the classic, upward gain margin); inf if none.
    """
    mag = [abs(v) for v in values]
    ph = [math.atan2(v.imag, v.real) for v in values]
    for i in range(1, len(ph)):  # unwrap
        d = ph[i] - ph[i - 1]
        ph[i] -= 2.0 * math.pi * round(d / (2.0 * math.pi))
    pm, gm = math.inf, math.inf
    for i in range(1, len(values)):
        m0, m1 = mag[i - 1], mag[i]
        if (m0 - 1.0) * (m1 - 1.0) < 0.0:
            t = (math.log(m0)) / (math.log(m0) - math.log(m1))
            p = math.degrees(ph[i - 1] + t * (ph[i] - ph[i - 1])) + 180.0
            p = (p + 180.0) % 360.0 - 180.0
            pm = min(pm, p)
        a0 = math.floor((ph[i - 1] - math.pi) / (2.0 * math.pi))
        a1 = math.floor((ph[i] - math.pi) / (2.0 * math.pi))
        if a0 != a1:
            target = (max(a0, a1)) * 2.0 * math.pi + math.pi
            t = (target - ph[i - 1]) / (ph[i] - ph[i - 1])
            m = math.exp(math.log(m0) + t * (math.log(m1) - math.log(m0)))
            if m < 1.0:
                gm = min(gm, -20.0 * math.log10(m))
    return pm, gm


#: The ideal stage (no inversion) is kept when it has at least this phase margin [deg] (and
#: GM_MIN_DB) on the model's rate loop and its 1-sigma corners: inverting a fast rate loop only
#: adds high-frequency gain that the first-order fit cannot vouch for.
IDEAL_PM_MIN_DEG = 35.0


def ideal_margins(
    gains: tuple[float, float, float], tau_s: float, delay_s: float,
    tau_sigma_pct: float = 0.0, delay_sigma_pct: float = 0.0,
) -> tuple[float, float]:
    """Worst (PM [deg], GM [dB]) of the ideal stage (Table 5 integrated once, rate loop
    assumed ideal) on the FOPDT rate loop and its 1-sigma corners."""
    corners = [(tau_s, delay_s)]
    ts, ds = tau_sigma_pct / 100.0, delay_sigma_pct / 100.0
    if ts > 0.0 or ds > 0.0:
        corners += [(tau_s * (1 + ts), delay_s * (1 + ds)), (tau_s * (1 - ts), delay_s * (1 + ds))]
    pm, gm = math.inf, math.inf
    for tt, dd in corners:
        p, g = margins([loop_gain(w, "attitude", gains, 0.0, 0.0, tt, dd) for w in _W])
        pm, gm = min(pm, p), min(gm, g)
    return pm, gm


def _worst(kind, gains, alpha, tau, delay, tau_sig, delay_sig, k_psi):
    corners = [(tau, delay)]
    if tau_sig > 0.0 or delay_sig > 0.0:
        corners += [(tau * (1 + tau_sig), delay * (1 + delay_sig)),
                    (max(tau * (1 - tau_sig), 1e-4), delay * (1 + delay_sig))]
    pm, gm = math.inf, math.inf
    for tt, dd in corners:
        p, g = margins([loop_gain(w, kind, gains, alpha, tau, tt, dd, k_psi) for w in _W])
        pm, gm = min(pm, p), min(gm, g)
    return pm, gm


@lru_cache(maxsize=64)
def design_axis(
    kind: str,
    gains: tuple[float, ...],
    tau_s: float,
    delay_s: float,
    tau_sigma_pct: float = 0.0,
    delay_sigma_pct: float = 0.0,
    k_psi: float = 0.0,
) -> RateAxisDesign:
    """Pick (alpha, bandwidth scale k) for one axis (see the module docstring).

    ``gains``: Table 5 (kp, ki, kd) for "attitude", (kp, ki) for "yaw"; ``tau_s``, ``delay_s``
    [s] and their sigmas [%] from ``Model.rate_loop``; ``k_psi`` [1/s]: the yaw-angle P.
    """
    ts, ds = tau_sigma_pct / 100.0, delay_sigma_pct / 100.0
    best: RateAxisDesign | None = None
    for k in _SCALES:
        g = _scaled(kind, gains, k)
        cands = []
        hf_k = tau_s * (g[2] if kind == "attitude" else g[0])
        for a in _ALPHAS:
            if abs(hf_k - a) > HF_GAIN_MAX + 1e-9:
                continue
            pm, gm = _worst(kind, g, a, tau_s, delay_s, ts, ds, k_psi)
            cands.append((pm >= PM_MIN_DEG and gm >= GM_MIN_DB, pm, a, gm))
        if not cands:
            continue
        ok = [c for c in cands if c[0]]
        if ok:
            _, pm, a, gm = max(ok, key=lambda c: c[1])
            return RateAxisDesign(tau_s, delay_s, a, k, pm, gm, True)
        # remember the most robust candidate in case no scale meets the targets
        c = max(cands, key=lambda c: min(c[1] / PM_MIN_DEG, c[3] / GM_MIN_DB))
        score = min(c[1] / PM_MIN_DEG, c[3] / GM_MIN_DB)
        if best is None or score > min(best.pm_deg / PM_MIN_DEG, best.gm_db / GM_MIN_DB):
            best = RateAxisDesign(tau_s, delay_s, c[2], k, c[1], c[3], False)
    if best is None:  # no alpha meets the high-frequency bound even at the smallest scale
        k = _SCALES[-1]
        g = _scaled(kind, gains, k)
        pm, gm = _worst(kind, g, 1.0, tau_s, delay_s, ts, ds, k_psi)
        best = RateAxisDesign(tau_s, delay_s, 1.0, k, pm, gm, False)
    return best


def _scaled(kind: str, gains: tuple[float, ...], k: float) -> tuple[float, ...]:
    if kind == "attitude":
        kp, ki, kd = gains
        return (kp * k * k, ki * k**3, kd * k)
    kp, ki = gains[0], gains[1]
    return (kp * k, ki * k * k)


scaled_gains = _scaled
