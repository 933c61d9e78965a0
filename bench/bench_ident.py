"""Identification time against log length: 30 s, 120 s and 600 s of 250 Hz data (synthetic,
with noise), per method: the longitudinal frequency-domain fit (6 parameters + delay + actuator
lag + transient) and the directional time-domain fit (2 + 2 + 2 nuisance). Target: a 120 s log
in < 5 s on the 2-core machine (both fits together)."""

from __future__ import annotations

import time

import numpy as np
from scipy import signal

from antx_offboard.files import load_model
from antx_offboard.ident import AxisData, identify_axis
from antx_offboard.model import statespace as ss
from antx_offboard.paths import default_model_path

TS = 0.004
LENGTHS_S = (30.0, 120.0, 600.0)


def _long_data(model, seconds: float, seed: int = 0) -> AxisData:
    sys_ = ss.longitudinal(model)
    A, B = sys_.A, sys_.B
    K = signal.place_poles(A, B, [-3.0, -4.0, -5.0]).gain_matrix
    Phi, Gam, *_ = signal.cont2discrete((A, B, np.eye(3), np.zeros((3, 1))), TS, method="zoh")
    t = np.arange(0.0, seconds, TS)
    T = seconds
    ph = 2 * np.pi * (0.5 * t + 14.5 * t ** 3 / (3 * T ** 2))
    inj = 0.015 * np.sin(ph) * np.clip(t / 3, 0, 1) * np.clip((T - t) / 2, 0, 1)
    _, _, x = signal.dlsim((Phi - Gam @ K, Gam, np.eye(3), np.zeros((3, 1)), TS), inj, t)
    u = (-(K @ x.T)).ravel() + inj
    rng = np.random.default_rng(seed)
    y = {n: x[:, i] + 0.05 * np.std(x[:, i]) * rng.standard_normal(len(t))
         for i, n in enumerate(sys_.states)}
    return AxisData("longitudinal", t, u, y, TS, band_hint_hz=(1.0, 15.0))


def _dir_data(model, seconds: float, seed: int = 0) -> AxisData:
    n = int(round(seconds / TS))
    seq = signal.max_len_seq(9)[0] * 2.0 - 1.0
    u = 0.04 * np.resize(np.repeat(seq, int(round(0.05 / TS))), n)
    t = np.arange(n) * TS
    _, y, _ = signal.lsim(signal.lti([model.value("N_d")], [1.0, -model.value("N_r")]), u, t,
                          interp=False)
    y = y + 0.005 * np.random.default_rng(seed).standard_normal(n)
    return AxisData("directional", t, u, {"r": y}, TS)


def run() -> dict:
    model = load_model(default_model_path())
    start = model.with_values({k: v * 1.15 for k, v in model.values().items()})
    out: dict = {"rate_hz": 1.0 / TS, "lengths_s": list(LENGTHS_S), "rows": []}
    for seconds in LENGTHS_S:
        row: dict = {"log_s": seconds}
        for name, make in (("frequency_long_s", _long_data), ("time_dir_s", _dir_data)):
            data = make(model, seconds)
            t0 = time.perf_counter()
            identify_axis(data, start)
            row[name] = time.perf_counter() - t0
        row["total_s"] = row["frequency_long_s"] + row["time_dir_s"]
        out["rows"].append(row)
    r120 = next(r for r in out["rows"] if r["log_s"] == 120.0)
    out["target_120s_under_5s"] = bool(r120["total_s"] < 5.0)
    return out


if __name__ == "__main__":
    res = run()
    print(f"{'log [s]':>8} {'freq long [s]':>14} {'time dir [s]':>13} {'total [s]':>10}")
    for r in res["rows"]:
        print(f"{r['log_s']:8.0f} {r['frequency_long_s']:14.3f} {r['time_dir_s']:13.3f} "
              f"{r['total_s']:10.3f}")
    print(f"120 s under 5 s: {res['target_120s_under_5s']}")
