"""Fit PX4's closed body-rate loop of an emulated plant as first order plus delay (per axis).

Not a benchmark: the script that produced the ``rate_loop`` blocks of configs/models/antx.yaml
and configs/models/sih_quadx.yaml. It puts the plant in trimmed hover, steps one body-rate
setpoint (the other two held at 0, thrust at hover) through the plant's own PX4-like rate loop
(PX4 default gains), records the rate, and fits by least squares (scipy.optimize.least_squares)

    rate(t) = A (1 - exp(-(t - delay) / tau))   for t > delay, 0 before

with unity gain, as the model's ``rate_loop`` block states it (rate/rate_sp = e^{-delay s} /
(tau s + 1)). The fit window is the first ``window_s`` seconds after the step: long enough to
cover the rise, short enough that the rate loop's slow integrator tail (which a first order
cannot show) weighs little.

    python bench/fit_rate_loop.py            # prints the YAML blocks for both vehicles
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from antx_offboard.files import load_model
from antx_offboard.paths import default_model_path
from antx_offboard.sim import Plant, QuadXPlant

AMPLITUDE_RAD_S = 0.3
WINDOWS_S = {"roll": 0.6, "pitch": 0.6, "yaw": 1.5}
AXES = ("roll", "pitch", "yaw")


def step_response(plant: Plant, axis: str, amplitude: float, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(t [s] after the step, rate [rad/s] of ``axis``) sampled every physics step."""
    plant.set_hover(20.0)
    sp = [0.0, 0.0, 0.0]
    sp[AXES.index(axis)] = amplitude
    n = round(duration_s / plant.params.dt_s)
    t, y = np.zeros(n), np.zeros(n)
    for k in range(n):
        plant.step_rates(sp[0], sp[1], sp[2], plant.hover_thrust)
        s = plant.state
        t[k] = s.t_s
        y[k] = (s.p, s.q, s.r)[AXES.index(axis)]
    return t, y


def fopdt(t: np.ndarray, amplitude: float, tau: float, delay: float) -> np.ndarray:
    return np.where(t > delay, amplitude * (1.0 - np.exp(-(t - delay) / tau)), 0.0)


def fit(t: np.ndarray, y: np.ndarray, amplitude: float) -> tuple[float, float, float]:
    """(tau_s, delay_s, rms error as a fraction of the step)."""
    res = least_squares(lambda x: fopdt(t, amplitude, x[0], x[1]) - y, x0=[0.05, 0.01],
                        bounds=([1e-4, 0.0], [5.0, 0.5]))
    tau, delay = float(res.x[0]), float(res.x[1])
    rms = float(np.sqrt(np.mean(res.fun ** 2))) / amplitude
    return tau, delay, rms


def rate_loop_of(make_plant) -> dict[str, tuple[float, float, float]]:  # type: ignore[no-untyped-def]
    out = {}
    for axis in AXES:
        t, y = step_response(make_plant(), axis, AMPLITUDE_RAD_S, WINDOWS_S[axis])
        out[axis] = fit(t, y, AMPLITUDE_RAD_S)
    return out


def _yaml(name: str, fits: dict[str, tuple[float, float, float]], gains: dict[str, float]) -> str:
    lines = [f"# {name}: fitted by bench/fit_rate_loop.py (step {AMPLITUDE_RAD_S} rad/s at hover)",
             "rate_loop:"]
    for axis, (tau, delay, rms) in fits.items():
        lines.append(f"  {axis}:     # fit window {WINDOWS_S[axis]} s, rms error {100 * rms:.1f} % of the step")
        lines.append(f"    tau_s:   {{value: {tau:.4f}, unit: s, sigma_pct: 10}}")
        lines.append(f"    delay_s: {{value: {delay:.4f}, unit: s, sigma_pct: 20}}")
    lines.append("  gains: {" + ", ".join(f"{k}: {v:g}" for k, v in gains.items()) + "}")
    return "\n".join(lines)


PX4_RATE_GAINS = {"MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_K": 1.0,
                  "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003, "MC_PITCHRATE_K": 1.0,
                  "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_YAWRATE_K": 1.0}


def main() -> int:
    model = load_model(default_model_path())
    print(_yaml("antx (sim.Plant, default rate loop)", rate_loop_of(lambda: Plant(model)), PX4_RATE_GAINS))
    print()
    print(_yaml("sih_quadx (sim.QuadXPlant)", rate_loop_of(QuadXPlant), PX4_RATE_GAINS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
