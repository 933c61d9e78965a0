"""Grey-box identification of one axis: ``identify_axis``, ``validate_axis``, ``to_model``.

- longitudinal / lateral: frequency-domain output error (``freqdomain``), outputs q, u / p, v
- directional / vertical: time-domain output error (``timedomain``), output r / w
- roll / pitch / yaw rate loop: first order plus delay, rate setpoint -> rate (time domain)

Every model axis may carry input dynamics exp(-s delay_s) / (tau_act_s s + 1) (the equivalent
time delay and the actuator lag that the thesis structures leave out); they are estimated
(default), fixed, or left out, and reported in ``AxisResult.extra``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..model import statespace
from ..model.params import (
    AXIS_PARAMS,
    DEFAULT_UNITS,
    AxisModel,
    Model,
    Parameter,
    RateLoopAxis,
    RateLoopModel,
)
from .freqdomain import (
    IdentError,
    excited_band,
    fit_frequency,
    fourier_data,
    frequency_response,
    model_and_transient,
)
from .stats import nrmse, vaf_pct
from .timedomain import fit_time, simulate_first_order
from .types import AxisData, AxisResult, Estimate, FreqResponse, OutputFit, TimeHistory

__all__ = ["AXIS_ALIASES", "DEFAULT_OUTPUTS", "RATE_OUTPUT", "identify_axis", "to_model",
           "validate_axis"]

#: CLI names -> axis names
AXIS_ALIASES = {"long": "longitudinal", "lat": "lateral", "dir": "directional", "vert": "vertical"}
DEFAULT_OUTPUTS: dict[str, tuple[str, ...]] = {
    "longitudinal": ("q", "u"), "lateral": ("p", "v"), "directional": ("r",), "vertical": ("w",),
}
#: rate-loop axis -> measured rate
RATE_OUTPUT = {"roll": "p", "pitch": "q", "yaw": "r"}
_STATES = {"longitudinal": ("u", "q", "theta"), "lateral": ("v", "p", "phi")}
_BUILD = {"longitudinal": statespace.longitudinal, "lateral": statespace.lateral}
#: control derivatives are never fixed at zero (the inversion divides by them)
_CONTROL = {"M_d", "L_d", "N_d", "Z_d", "X_d", "Y_d"}
#: minimum window [s] of a time-domain fit
MIN_WINDOW_S = 2.0


def _scale(v: np.ndarray, floor: np.ndarray) -> np.ndarray:
    return np.where(np.abs(v) > floor, np.abs(v), floor)


def _check(data: AxisData, outputs: Sequence[str]) -> None:
    n = len(data.u)
    if not (data.Ts > 0 and np.isfinite(data.Ts)):
        raise IdentError(f"{data.axis}: sample period {data.Ts!r} s is not positive")
    if n < 16 or n * data.Ts < MIN_WINDOW_S:
        raise IdentError(f"{data.axis}: window of {n * data.Ts:.2f} s ({n} samples) is too short "
                         f"(need >= {MIN_WINDOW_S:g} s)")
    if not np.all(np.isfinite(data.u)):
        raise IdentError(f"{data.axis}: input has non-finite samples")
    if np.std(data.u) <= 1e-12 * max(1.0, float(np.max(np.abs(data.u)))):
        raise IdentError(f"{data.axis}: the input is constant over the window: no excitation")
    for k in outputs:
        if k not in data.y:
            raise IdentError(f"{data.axis}: output {k!r} missing (have {sorted(data.y)})")
        if not np.all(np.isfinite(data.y[k])):
            raise IdentError(f"{data.axis}: output {k} has non-finite samples")


def _input_dyn_spec(delay: bool | float, lag: bool | float) -> list[tuple[str, float, bool]]:
    """[(name, start or fixed value, free)] of the input dynamics."""
    out = []
    for name, opt, start in (("delay_s", delay, 0.01), ("tau_act_s", lag, 0.02)):
        if opt is True:
            out.append((name, start, True))
        elif opt is not False and opt is not None and float(opt) > 0.0:
            out.append((name, float(opt), False))
    return out


def identify_axis(data: AxisData, start: Model, *, band_hz: tuple[float, float] | None = None,
                  outputs: Sequence[str] | None = None, delay: bool | float = True,
                  actuator_lag: bool | float = True, fixed: Mapping[str, float] | None = None,
                  coherence_min: float = 0.6, sigma_threshold_pct: float = 50.0,
                  fix_flagged: bool = False) -> AxisResult:
    """Identify one axis from ``data`` starting at the values of ``start``.

    Parameters
    ----------
    data : the window (``AxisData.axis`` in longitudinal|lateral|directional|vertical|roll|
        pitch|yaw; the last three fit the rate loop, tau_s and delay_s).
    start : starting values (``--model`` or the default model).
    band_hz : (fmin, fmax) [Hz] of the frequency-domain fit; default ``data.band_hint_hz``,
        else the band where the input spectrum is within 20 dB of its peak.
    outputs : outputs fitted (default ``DEFAULT_OUTPUTS``).
    delay, actuator_lag : True estimate, a number [s] fixes it, False leaves it out.
    fixed : parameters held at the given values (e.g. ``{"Y_p": 0.0}``).
    coherence_min : squared coherence below which a frequency is not used.
    sigma_threshold_pct : parameters with a larger sigma % are flagged.
    fix_flagged : fix the flagged parameters at zero and re-estimate (not control derivatives).
    """
    axis = data.axis
    if axis in RATE_OUTPUT:
        return _identify_rate(data, start, delay=delay, sigma_threshold_pct=sigma_threshold_pct)
    if axis not in AXIS_PARAMS:
        raise IdentError(f"unknown axis {axis!r} (longitudinal, lateral, directional, vertical, "
                         "roll, pitch, yaw)")
    outs = tuple(outputs or DEFAULT_OUTPUTS[axis])
    _check(data, outs)
    fixed = dict(fixed or {})
    res = _identify_model_axis(data, start, outs, band_hz, delay, actuator_lag, fixed,
                               coherence_min, sigma_threshold_pct)
    if fix_flagged:
        drop = [k for k in res.flagged if k not in _CONTROL and k not in fixed]
        if drop:
            fixed.update({k: 0.0 for k in drop})
            res = _identify_model_axis(data, start, outs, res.band_hz, delay, actuator_lag, fixed,
                                       coherence_min, sigma_threshold_pct)
            res = replace(res, refit=True)
    return res


def _identify_model_axis(data: AxisData, start: Model, outs: tuple[str, ...],
                         band_hz: tuple[float, float] | None, delay: bool | float,
                         lag: bool | float, fixed: dict[str, float], coherence_min: float,
                         threshold: float) -> AxisResult:
    axis = data.axis
    names = AXIS_PARAMS[axis]
    base = {k: start.value(k) for k in names}
    base.update({k: v for k, v in fixed.items() if k in base})
    dyn = _input_dyn_spec(delay, lag)
    dyn_vals = {n: v for n, v, _ in dyn}
    free = [k for k in names if k not in fixed] + [n for n, _, f in dyn if f]
    unknown = set(fixed) - set(names)
    if unknown:
        raise IdentError(f"{axis}: cannot fix {sorted(unknown)}: not parameters of this axis")
    theta0 = np.array([base[k] if k in base else dyn_vals[k] for k in free], dtype=float)
    floor = np.array([1e-2 if k in dyn_vals else 1.0 for k in free])
    scale = _scale(theta0, floor)

    def split(theta: np.ndarray) -> tuple[dict[str, float], dict[str, float]]:
        vals, dv = dict(base), dict(dyn_vals)
        for k, v in zip(free, theta, strict=True):
            (dv if k in dv else vals)[k] = float(v)
        return vals, dv

    if axis in _BUILD:
        return _fit_freq_axis(data, start, outs, band_hz, free, theta0, scale, split, fixed,
                              dyn, coherence_min, threshold)
    return _fit_time_axis(data, outs, free, theta0, scale, split, fixed, dyn, threshold)


def _estimates(axis: str, free: list[str], theta: np.ndarray, sigma: np.ndarray,
               vals: dict[str, float], dv: dict[str, float], fixed: Mapping[str, float],
               dyn: list[tuple[str, float, bool]], threshold: float
               ) -> tuple[dict[str, Estimate], dict[str, Estimate]]:
    fs = dict(zip(free, zip(theta, sigma, strict=True), strict=True))
    params: dict[str, Estimate] = {}
    for k in AXIS_PARAMS[axis]:
        unit = DEFAULT_UNITS[k]
        if k in fs:
            v, s = fs[k]
            e = Estimate(k, float(v), unit, float(s))
            params[k] = replace(e, flagged=bool(e.sigma_pct > threshold))
        else:
            params[k] = Estimate(k, float(vals[k]), unit, 0.0, fixed=True)
    extra: dict[str, Estimate] = {}
    for n, v, f in dyn:
        if f:
            extra[n] = Estimate(n, float(fs[n][0]), "s", float(fs[n][1]))
        else:
            extra[n] = Estimate(n, float(v), "s", 0.0, fixed=True)
    return params, extra


def _ab(axis: str, start: Model, vals: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    ss = _BUILD[axis](start.with_values(vals))
    return ss.A, ss.B


def _fit_freq_axis(data: AxisData, start: Model, outs: tuple[str, ...],
                   band_hz: tuple[float, float] | None, free: list[str], theta0: np.ndarray,
                   scale: np.ndarray, split: Any, fixed: Mapping[str, float],
                   dyn: list[tuple[str, float, bool]], coherence_min: float,
                   threshold: float) -> AxisResult:
    axis = data.axis
    band = band_hz or data.band_hint_hz or excited_band(data.u, data.Ts)
    _check_band(band, data)
    fd = fourier_data(data.t, data.u, {k: data.y[k] for k in outs}, data.Ts, band)
    rows = [_STATES[axis].index(k) for k in outs]

    def model_fn(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        vals, dv = split(theta)
        A, B = _ab(axis, start, vals)
        return model_and_transient(A, B, rows, fd.f_hz, data.Ts, dv.get("delay_s", 0.0),
                                   dv.get("tau_act_s"))

    ff = fit_frequency(fd, outs, model_fn, theta0, scale, coherence_min)
    H_fit = model_fn(ff.theta)[0]
    vals, dv = split(ff.theta)
    params, extra = _estimates(axis, free, ff.theta, ff.sigma, vals, dv, fixed, dyn, threshold)
    fit, freq = {}, {}
    for k in outs:
        m = ff.used[k]
        fit[k] = _freq_fit(fd.Y[k][m], ff.yhat[k][m])
        freq[k] = FreqResponse(fd.f_hz, fd.H_measured[k], H_fit[:, outs.index(k)],
                               fd.coherence[k], m)
    used_f = np.concatenate([fd.f_hz[ff.used[k]] for k in outs])
    th = _band_limited_history(data, outs, fd.band_hz, H_fit, fd.f_hz)
    return AxisResult(
        axis=axis, method="frequency", parameters=params, extra=extra, fit=fit,
        band_hz=(float(used_f.min()), float(used_f.max())), outputs=outs,
        n_samples=len(data.u), duration_s=data.duration_s, sigma_threshold_pct=threshold,
        freq=freq, time=th,
        coherence_mean={k: float(np.mean(fd.coherence[k])) for k in outs},
    )


def _check_band(band: tuple[float, float], data: AxisData) -> None:
    lo, hi = band
    if not (0 <= lo < hi):
        raise IdentError(f"band {lo:g},{hi:g} Hz: need 0 <= FMIN < FMAX")
    nyq = 0.5 / data.Ts
    if hi > nyq:
        raise IdentError(f"band {lo:g},{hi:g} Hz: FMAX above the Nyquist frequency {nyq:g} Hz")


def _freq_fit(Y: np.ndarray, Yhat: np.ndarray) -> OutputFit:
    """VAF and NRMSE over the fit band (Parseval: the band-limited time-domain figures)."""
    num = float(np.sum(np.abs(Y - Yhat) ** 2))
    den = float(np.sum(np.abs(Y) ** 2))
    if den == 0.0:
        return OutputFit(float("nan"), float("nan"))
    return OutputFit(100.0 * (1.0 - num / den), float(np.sqrt(num / den)))


def _band_limited_history(data: AxisData, outs: Sequence[str], band: tuple[float, float],
                          H: np.ndarray, f_fit: np.ndarray) -> TimeHistory:
    n = len(data.u)
    f_all = np.fft.rfftfreq(n, data.Ts)
    sel = np.isin(f_all, f_fit)
    Uf = np.fft.rfft(data.u)
    meas, mod = {}, {}
    for j, k in enumerate(outs):
        Yf = np.fft.rfft(data.y[k])
        Ym = np.zeros_like(Yf)
        Ym[sel] = Yf[sel]
        Yh = np.zeros_like(Yf)
        Yh[sel] = H[:, j] * Uf[sel]
        meas[k] = np.fft.irfft(Ym, n)
        mod[k] = np.fft.irfft(Yh, n)
    return TimeHistory(data.t, data.u, meas, mod)


def _time_model(axis: str, data: AxisData, split: Any, free: list[str]) -> Any:
    t, u, Ts = data.t, data.u, data.Ts
    a_name, b_name = AXIS_PARAMS[axis]

    def model_fn(theta: np.ndarray) -> np.ndarray:
        vals, dv = split(theta[:-2])
        x0, ub = float(theta[-2]), float(theta[-1])
        return simulate_first_order(t, u, Ts, vals[a_name], vals[b_name], x0,
                                    dv.get("delay_s", 0.0), dv.get("tau_act_s", 0.0), ub)

    return model_fn


def _fit_time_axis(data: AxisData, outs: tuple[str, ...], free: list[str], theta0: np.ndarray,
                   scale: np.ndarray, split: Any, fixed: Mapping[str, float],
                   dyn: list[tuple[str, float, bool]], threshold: float) -> AxisResult:
    axis = data.axis
    (out,) = outs
    y = np.asarray(data.y[out], dtype=float)
    model_fn = _time_model(axis, data, split, free)
    # nuisance terms: initial state and input bias (trim error)
    u_scale = max(float(np.std(data.u)), 1e-9)
    th0 = np.concatenate([theta0, [float(y[0]), 0.0]])
    sc = np.concatenate([scale, [max(float(np.std(y)), 1e-9), u_scale]])
    tf = fit_time(y, model_fn, th0, sc)
    n = len(free)
    vals, dv = split(tf.theta[:n])
    params, extra = _estimates(axis, free, tf.theta[:n], tf.sigma[:n], vals, dv, fixed, dyn,
                               threshold)
    unit_x = "m/s" if axis == "vertical" else "rad/s"
    extra = {**extra,
             "x0": Estimate("x0", float(tf.theta[n]), unit_x, float(tf.sigma[n])),
             "u_bias": Estimate("u_bias", float(tf.theta[n + 1]), "-", float(tf.sigma[n + 1]))}
    return AxisResult(
        axis=axis, method="time", parameters=params, extra=extra,
        fit={out: OutputFit(vaf_pct(y, tf.yhat), nrmse(y, tf.yhat))}, band_hz=None,
        outputs=outs, n_samples=len(y), duration_s=data.duration_s,
        sigma_threshold_pct=threshold,
        time=TimeHistory(data.t, data.u, {out: y}, {out: tf.yhat}),
    )


def _identify_rate(data: AxisData, start: Model, *, delay: bool | float,
                   sigma_threshold_pct: float) -> AxisResult:
    out = RATE_OUTPUT[data.axis]
    _check(data, (out,))
    y = np.asarray(data.y[out], dtype=float)
    t, u, Ts = data.t, data.u, data.Ts
    rl = start.rate_loop.axis(data.axis) if start.rate_loop is not None else None
    tau0 = rl.tau_s.value if rl is not None else 0.05
    d0 = rl.delay_s.value if rl is not None else 0.01
    fit_delay = delay is True
    d_fixed = 0.0 if delay is False else (d0 if delay is True else float(delay))

    def model_fn(theta: np.ndarray) -> np.ndarray:
        tau = abs(float(theta[0]))
        d = float(theta[1]) if fit_delay else d_fixed
        x0, ub = float(theta[-2]), float(theta[-1])
        return simulate_first_order(t, u, Ts, -1.0 / tau, 1.0 / tau, x0, max(d, 0.0), 0.0, ub)

    th0 = [tau0] + ([max(d0, 0.005)] if fit_delay else []) + [float(y[0]), 0.0]
    sc = [max(tau0, 0.01)] + ([0.01] if fit_delay else []) + [
        max(float(np.std(y)), 1e-9), max(float(np.std(u)), 1e-9)]
    tf = fit_time(y, model_fn, np.array(th0), np.array(sc))
    tau = Estimate("tau_s", abs(float(tf.theta[0])), "s", float(tf.sigma[0]))
    params = {"tau_s": replace(tau, flagged=bool(tau.sigma_pct > sigma_threshold_pct))}
    if fit_delay:
        d = Estimate("delay_s", max(float(tf.theta[1]), 0.0), "s", float(tf.sigma[1]))
        params["delay_s"] = replace(d, flagged=bool(d.sigma_pct > sigma_threshold_pct))
    else:
        params["delay_s"] = Estimate("delay_s", d_fixed, "s", 0.0, fixed=True)
    return AxisResult(
        axis=data.axis, method="time", parameters=params, extra={},
        fit={out: OutputFit(vaf_pct(y, tf.yhat), nrmse(y, tf.yhat))}, band_hz=None,
        outputs=(out,), n_samples=len(y), duration_s=data.duration_s,
        sigma_threshold_pct=sigma_threshold_pct,
        time=TimeHistory(t, u, {out: y}, {out: tf.yhat}),
    )


def _result_values(res: AxisResult) -> tuple[dict[str, float], dict[str, float]]:
    return ({k: e.value for k, e in res.parameters.items()},
            {k: e.value for k, e in res.extra.items()})


def validate_axis(res: AxisResult, data: AxisData, start: Model,
                  coherence_min: float = 0.6) -> dict[str, OutputFit]:
    """VAF and NRMSE of the identified axis on other data (a validation flight).

    Frequency-domain axes: over the identified band (bins with coherence >= ``coherence_min``).
    Time-domain axes: the model simulated on the validation input with only its initial state
    and input bias re-estimated.
    """
    vals, ex = _result_values(res)
    if res.method == "frequency":
        _check(data, res.outputs)
        assert res.band_hz is not None
        fd = fourier_data(data.t, data.u, {k: data.y[k] for k in res.outputs}, data.Ts,
                          res.band_hz)
        A, B = _ab(res.axis, start, vals)
        rows = [_STATES[res.axis].index(k) for k in res.outputs]
        H = frequency_response(A, B, rows, fd.f_hz, data.Ts, ex.get("delay_s", 0.0),
                               ex.get("tau_act_s"))
        out = {}
        for j, k in enumerate(res.outputs):
            m = fd.coherence[k] >= coherence_min
            if not np.any(m):
                m = np.ones(len(fd.f_hz), bool)
            out[k] = _freq_fit(fd.Y[k][m], H[m, j] * fd.U[m])
        return out
    (k,) = res.outputs
    _check(data, (k,))
    y = np.asarray(data.y[k], dtype=float)
    t, u, Ts = data.t, data.u, data.Ts
    if res.axis in RATE_OUTPUT:
        a, b, d, lag = -1 / vals["tau_s"], 1 / vals["tau_s"], vals["delay_s"], 0.0
    else:
        a_name, b_name = AXIS_PARAMS[res.axis]
        a, b = vals[a_name], vals[b_name]
        d, lag = ex.get("delay_s", 0.0), ex.get("tau_act_s", 0.0)

    def model_fn(theta: np.ndarray) -> np.ndarray:
        return simulate_first_order(t, u, Ts, a, b, float(theta[0]), d, lag, float(theta[1]))

    tf = fit_time(y, model_fn, np.array([float(y[0]), 0.0]),
                  np.array([max(float(np.std(y)), 1e-9), max(float(np.std(u)), 1e-9)]))
    return {k: OutputFit(vaf_pct(y, tf.yhat), nrmse(y, tf.yhat))}


def to_model(start: Model, results: Sequence[AxisResult], *, name: str | None = None,
             meta: Mapping[str, Any] | None = None, source: str | None = None) -> Model:
    """The start model with the identified axes (values and sigma %) replaced, the rate_loop
    block from rate-axis results (axes not identified keep the start model's), and ``meta``
    as the provenance keys. A rate loop needs all three axes (from results or ``start``)."""
    axes = {a: start.axis(a) for a in AXIS_PARAMS}
    rate: dict[str, RateLoopAxis] = {}
    for res in results:
        if res.axis in AXIS_PARAMS:
            axes[res.axis] = AxisModel(res.axis, {
                k: Parameter(e.value, e.unit, _pct(e)) for k, e in res.parameters.items()})
        elif res.axis in RATE_OUTPUT:
            p = res.parameters
            rate[res.axis] = RateLoopAxis(Parameter(p["tau_s"].value, "s", _pct(p["tau_s"])),
                                          Parameter(p["delay_s"].value, "s", _pct(p["delay_s"])))
    for k in ("M_d", "L_d", "N_d", "Z_d"):
        ax = next(a for a, names in AXIS_PARAMS.items() if k in names)
        if axes[ax].params[k].value == 0.0:
            raise IdentError(f"identified {k} is zero: the model cannot be inverted")
    rate_loop = start.rate_loop
    if rate:
        missing = [a for a in RATE_OUTPUT if a not in rate]
        if missing and start.rate_loop is None:
            raise IdentError(f"rate loop identified on {', '.join(rate)} only; the model file "
                             f"needs {', '.join(missing)} too (give logs that excite them, or "
                             "--model with a rate_loop block)")
        for a in missing:
            assert start.rate_loop is not None
            rate[a] = start.rate_loop.axis(a)
        rate_loop = RateLoopModel(rate["roll"], rate["pitch"], rate["yaw"],
                                  dict(start.rate_loop.gains) if start.rate_loop else {})
    return replace(start, name=name or start.name, source=source if source is not None
                   else start.source, meta=dict(meta or {}), rate_loop=rate_loop, **axes)


def _pct(e: Estimate) -> float:
    v = e.sigma_pct
    return float(v) if np.isfinite(v) else 1e6
