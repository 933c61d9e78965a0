"""Analysis times: pre-flight check, Monte Carlo with nu-gap for 100/1000/10000 samples, mu, and
the full ``analyze`` report, on the thesis model and gains (torque stage, and the default rates
stage). Target: Monte Carlo 1000 with nu-gap < 10 s on a 2-core machine."""

from __future__ import annotations

import time

from antx_offboard.analysis.montecarlo import monte_carlo
from antx_offboard.analysis.mu import loop_mu
from antx_offboard.analysis.preflight import preflight
from antx_offboard.analysis.report import analyze
from antx_offboard.files import load_config, load_model
from antx_offboard.paths import default_model_path


def _t(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def run(sizes: tuple[int, ...] = (100, 1000, 10000)) -> dict:
    cfg = load_config().controller
    model = load_model(default_model_path())
    out: dict[str, float] = {}
    preflight(model, cfg)  # warm-up (imports, caches)
    out["preflight_rates_ms"] = min(_t(lambda: preflight(model, cfg)) for _ in range(3)) * 1e3
    out["preflight_torque_ms"] = min(
        _t(lambda: preflight(model, cfg, output="torque")) for _ in range(3)) * 1e3
    for stage in ("torque", "rates"):
        for n in sizes:
            out[f"mc_nugap_{stage}_{n}_s"] = _t(
                lambda s=stage, k=n: monte_carlo(model, cfg, output=s, samples=k, seed=0))
        out[f"mu_{stage}_s"] = _t(lambda s=stage: loop_mu(model, cfg, output=s))
        out[f"analyze_{stage}_1000_s"] = _t(
            lambda s=stage: analyze(model, cfg, output=s, samples=1000))
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k:28s} {v:10.3f}")
