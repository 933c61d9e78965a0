"""Identification data from a flight log: the excitation window of each excited axis as
``antx_offboard.ident.AxisData`` (the shell side of ``antx-offboard identify``).

- Window: the ``excite`` phase of ``/experiment/phase`` plus the first ``TAIL_S`` of ``recover``
  (the response dies out inside the window: less leakage), on the ``/command`` ticks resampled
  uniformly at the control rate (``export.identification_arrays``: outputs are the latest
  telemetry at or before each tick, so input and outputs are aligned on the controller clock).
- Input: the total control input on the axis. Torque stage: the commanded torque/thrust on
  ``/command`` (controller + injection). Rates stage (or a baseline law flying rates): the
  torques reconstructed from ``/vehicle/actuator_outputs`` (ACTUATOR_OUTPUT_STATUS motor
  commands) by inverting the quad-X allocation of the CA_ROTOR* parameters in the log metadata.
  Rate-loop data (``axis="rate"``): the rate setpoints on ``/command`` -> p, q, r.
- Trim (median over ``settle``) removed. The window ends are handled by the fit (the transient
  term of the finite Fourier transform, ``ident.freqdomain``), not by a separate detrend.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import detrend

from ..errors import ConfigError, LogError
from ..ident import AxisData
from ..ident.allocation import invert_allocation, rotors_from_params
from ..ident.freqdomain import IdentError
from ..model.allocation import allocation_matrix
from .axes import CHANNEL_AXIS, experiment_record
from .export import identification_arrays
from .reader import open_log
from .schemas import ATTITUDE, COMMAND, EXCITATION, LOCAL_POSITION, PHASE
from .tables import read_tables

__all__ = ["ACTUATOR_OUTPUTS", "LogIdentData", "read_ident_data", "rotor_parameters"]

#: the vehicle parameters the daemon reads at start (flightlog/schemas.py PARAMS)
VEHICLE_PARAMS = "/vehicle/params"

#: the channel of ACTUATOR_OUTPUT_STATUS (motor commands), logged by the daemon
ACTUATOR_OUTPUTS = "/vehicle/actuator_outputs"
#: seconds of the recover phase kept after the excitation
TAIL_S = 1.0
#: linear detrend of the frequency-domain windows (off: the fit estimates the transient term
#: of the finite record, which a separate detrend of input and outputs would distort)
DETREND = False
_MODEL_AXES = ("longitudinal", "lateral", "directional", "vertical")
_FREQ_AXES = ("longitudinal", "lateral")
#: rate-loop axis -> (identification_arrays axis whose /command channel is its setpoint, output)
_RATE_SRC = {"roll": ("lateral", "p_rad_s", "p"), "pitch": ("longitudinal", "q_rad_s", "q"),
             "yaw": ("directional", "r_rad_s", "r")}
_STATE_OF = {"u_m_s": "u", "q_rad_s": "q", "theta_rad": "theta", "v_m_s": "v", "p_rad_s": "p",
             "phi_rad": "phi", "r_rad_s": "r", "psi_rad": "psi", "w_m_s": "w"}
#: allocation column per /command input channel
_ALLOC_COL = {"roll": 0, "pitch": 1, "yaw": 2, "thrust": 3}


@dataclass
class LogIdentData:
    """What one log gives: its excited axes and the identification windows asked for."""

    path: Path
    experiment: str
    output_stage: str
    excited: list[str]
    rate_hz: float
    data: dict[str, AxisData] = field(default_factory=dict)
    input_source: str = ""  #: "command" | "actuator_outputs"
    #: the vehicle's parameters the daemon logged at start (/vehicle/params), empty if none
    vehicle_params: dict[str, float] = field(default_factory=dict)


def rotor_parameters(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, float] | None:
    """The CA_ROTOR* parameters from the log metadata: any record holding ``CA_ROTOR_COUNT``
    as a key (values as strings, MCAP metadata), or a JSON mapping in one of its values."""
    for rec in metadata.values():
        cand: list[Mapping[str, Any]] = [rec]
        for v in rec.values():
            if isinstance(v, str) and v.strip().startswith("{") and "CA_ROTOR" in v:
                try:
                    parsed = json.loads(v)
                except ValueError:
                    continue
                if isinstance(parsed, Mapping):
                    cand.append(parsed)
                    cand.extend(x for x in parsed.values() if isinstance(x, Mapping))
        for c in cand:
            if "CA_ROTOR_COUNT" in c:
                out = {}
                for k, v in c.items():
                    if str(k).startswith("CA_ROTOR"):
                        try:
                            out[str(k)] = float(v)
                        except (TypeError, ValueError):
                            continue
                return out
    return None


def _excited(tables: Any, metadata: Mapping[str, Mapping[str, str]], log: object) -> list[str]:
    found: list[str] = []
    exc = tables.get(EXCITATION)
    if exc is not None and len(exc) and exc.get("channel") is not None:
        for c in dict.fromkeys(str(v) for v in exc.columns["channel"]):
            ax = CHANNEL_AXIS.get(c)
            if ax and ax not in found:
                found.append(ax)
    if not found:
        rec = experiment_record(metadata, log)
        if rec.get("axis") in _MODEL_AXES:
            found.append(str(rec["axis"]))
    return [a for a in _MODEL_AXES if a in found]


def _band_hint(metadata: Mapping[str, Mapping[str, str]], log: object
               ) -> tuple[float, float] | None:
    rec = experiment_record(metadata, log)
    name = rec.get("name")
    if not name:
        return None
    try:
        from ..files import load_experiment

        sig = load_experiment(str(name)).signal
    except ConfigError:  # experiment no longer in the catalogue: band from the spectrum
        return None
    f0, f1 = getattr(sig, "f_start_hz", None), getattr(sig, "f_end_hz", None)
    if f0 is None or f1 is None:
        return None
    return float(min(f0, f1)), float(max(f0, f1))


def _actuator_torques(log: Any, path: Path, metadata: Mapping[str, Mapping[str, str]],
                      times_ns: np.ndarray) -> np.ndarray:
    """(k, 4) roll, pitch, yaw, thrust reconstructed from the motor commands at ``times_ns``."""
    msgs = log.walk_messages(ACTUATOR_OUTPUTS) if ACTUATOR_OUTPUTS in log.topics else []
    if not msgs:
        raise LogError(f"{path}: rates-stage log without {ACTUATOR_OUTPUTS} "
                       "(ACTUATOR_OUTPUT_STATUS)"
                       ": the applied torques cannot be reconstructed")
    params = rotor_parameters(metadata)
    if params is None and VEHICLE_PARAMS in log.topics:
        # the daemon logs the vehicle's parameters, CA_ROTOR* among them, on /vehicle/params
        for m in log.messages(VEHICLE_PARAMS):
            d = m.data.get("params") if isinstance(m.data, Mapping) else None
            if isinstance(d, Mapping) and "CA_ROTOR_COUNT" in d:
                params = {str(k): float(v) for k, v in d.items() if str(k).startswith("CA_ROTOR")}
                break
    if params is None:
        raise LogError(f"{path}: no CA_ROTOR* parameters in the log (metadata or /vehicle/params): "
                       "the motor commands cannot be mapped to torques")
    try:
        mix = allocation_matrix(rotors_from_params(params, str(path)))
    except IdentError as exc:
        raise LogError(str(exc)) from None
    n = mix.shape[0]
    lt, rows = [], []
    for m in msgs:
        d = m.data
        vals = d.get("outputs", d.get("actuator")) if isinstance(d, Mapping) else None
        if vals is None:
            continue
        vals = list(vals)[:n]
        if len(vals) < n:
            continue
        lt.append(m.log_time_ns)
        rows.append(vals)
    if not rows:
        raise LogError(f"{path}: {ACTUATOR_OUTPUTS} has no message with {n} outputs")
    lt_a = np.asarray(lt, dtype=np.int64)
    motors = np.asarray(rows, dtype=float)
    idx = np.clip(np.searchsorted(lt_a, times_ns, side="right") - 1, 0, len(lt_a) - 1)
    return invert_allocation(motors[idx], mix)


def read_ident_data(path: str | os.PathLike[str], axes: Sequence[str] | None = None,
                    rate: bool = False, skip_s: float = 0.0) -> LogIdentData:
    """The identification windows of ``path``.

    ``axes``: model axes wanted (default: the excited ones). ``rate``: rate-loop data for
    roll, pitch and yaw instead (rates-stage logs). ``skip_s``: seconds dropped at the start of
    each window (transients of the take-off or settle still dying out). One-line ``LogError``
    when the log has no
    excitation window, did not excite a requested axis, or is a rates-stage log without
    actuator outputs.
    """
    p = Path(path)
    with open_log(p) as log:
        metadata = dict(log.metadata)
        present = set(log.topics)
        need = {COMMAND, PHASE, EXCITATION, ATTITUDE, LOCAL_POSITION} & present
        if COMMAND not in present:
            raise LogError(f"{p}: no {COMMAND} messages: not a flight with commands")
        tables = read_tables(log, need)
        flight = metadata.get("flight", {})
        try:
            rate_hz = float(flight.get("rate_hz", "250"))
        except ValueError:
            rate_hz = 250.0
        cmd = tables[COMMAND]
        stage_col = cmd.get("output")
        stage = "rates"
        if stage_col is not None and len(stage_col):
            # the stage the experiment's law flew (take-off and climb fly the baseline, rates)
            law_col = cmd.get("law")
            law = flight.get("law")
            flown: list[str] = []
            if law_col is not None and law:
                flown = [str(st) for st, lw in zip(stage_col, law_col) if str(lw) == law]
            flown = flown or [str(st) for st in stage_col]
            stage = max(set(flown), key=flown.count)
        experiment = str(experiment_record(metadata, p).get("name") or "")
        excited = _excited(tables, metadata, p)
        out = LogIdentData(p, experiment, stage, excited, rate_hz)
        if VEHICLE_PARAMS in present:
            for m in log.messages(VEHICLE_PARAMS):
                d = m.data.get("params") if isinstance(m.data, Mapping) else None
                if isinstance(d, Mapping):
                    out.vehicle_params = {str(k): float(v) for k, v in d.items()
                                          if isinstance(v, (int, float)) and not isinstance(v, bool)}
                    break
        ph = tables.get(PHASE)
        has_excite = ph is not None and len(ph) and any(
            str(x).lower() == "excite" for x in ph.columns.get("phase", []))
        if rate:
            if stage != "rates":
                raise LogError(f"{p}: --axis rate needs a rates-stage flight (rate setpoints); "
                               f"this one flew the {stage} stage")
            return _rate_data(out, tables, metadata, bool(has_excite), skip_s)
        if not has_excite:
            raise LogError(f"{p}: no excitation window (no 'excite' phase in {PHASE})")
        want = list(axes) if axes else excited
        if not want:
            raise LogError(f"{p}: no excited axis found ({EXCITATION} is empty and the "
                           "experiment record names no axis)")
        for a in want:
            if a not in excited:
                did = ", ".join(excited) or "no axis"
                raise LogError(f"{p}: the log did not excite the {a} axis "
                               f"(experiment {experiment or '?'} excited {did})")
        arrays = {k: _uniform(v, rate_hz) for k, v in
                  identification_arrays(tables, axes=want, metadata=metadata).items()}
        band = _band_hint(metadata, p)
        torques = None
        if stage == "rates" and any(a != "vertical" for a in want):
            lt0 = next(iter(arrays.values())).log_time_ns
            torques = _actuator_torques(log, p, metadata, lt0)
            out.input_source = "actuator_outputs"
        else:
            out.input_source = "command"
    for a in want:
        arr = arrays.get(a)
        if arr is None:
            raise LogError(f"{p}: no /command.{a} input column")
        win = _window(arr.phase, arr.t, skip_s)
        if not np.any(win):
            raise LogError(f"{p}: no excitation window for {a}"
                           + (f" after skipping {skip_s:g} s" if skip_s else ""))
        if torques is not None:
            u_full = torques[:, _ALLOC_COL[arr.input_name]]
        else:
            u_full = arr.u
        u = u_full - _trim(u_full, arr.phase)
        ys = {}
        for j, name in enumerate(arr.y_names):
            ys[_STATE_OF[name]] = arr.y[:, j] - arr.y_trim[j]
        u_w = u[win]
        y_w = {k: v[win] for k, v in ys.items()}
        bad = [k for k, v in y_w.items() if not np.all(np.isfinite(v))]
        for k in bad:  # telemetry not yet received at the window start: hold the first value
            v = y_w[k]
            ok = np.isfinite(v)
            if not ok.any():
                raise LogError(f"{p}: no telemetry for output {k} in the excitation window")
            y_w[k] = np.interp(np.arange(len(v)), np.flatnonzero(ok), v[ok])
        if a in _FREQ_AXES and DETREND:
            u_w = detrend(u_w)
            y_w = {k: detrend(v) for k, v in y_w.items()}
        t_w = arr.t[win] - arr.t[win][0]
        out.data[a] = AxisData(a, t_w, u_w, y_w, float(arr.Ts), source=str(p),
                               band_hint_hz=band if a in _FREQ_AXES else None,
                               input_name=arr.input_name)
    return out


def _uniform(arr: Any, rate_hz: float) -> Any:
    """The arrays on a uniform grid of the controller clock: as they are when the ticks already
    are (lockstep: every tick one period), else the nearest tick to each grid point for the
    input and phase (held commands) and linear interpolation for the outputs. (Nearest, not
    latest-at-or-before: float round-off in the tick times would shift the input by one
    sample at random ticks, a fraction-of-a-sample delay error.)"""
    t = arr.t
    if len(t) < 3:
        return arr
    dt = np.diff(t)
    ts = 1.0 / rate_hz
    if np.all(np.abs(dt - ts) < 0.01 * ts):
        arr.Ts = ts
        return arr
    tg = np.arange(0.0, t[-1] + 0.5 * ts, ts)
    near = np.clip(np.searchsorted(t, tg - 0.5 * ts, side="left"), 0, len(t) - 1)
    y = np.column_stack([np.interp(tg, t, arr.y[:, j]) for j in range(arr.y.shape[1])])
    arr.u, arr.injection, arr.phase = arr.u[near], arr.injection[near], arr.phase[near]
    arr.log_time_ns, arr.time_s = arr.log_time_ns[near], arr.time_s[near]
    arr.y, arr.t, arr.Ts = y, tg, ts
    arr.excite = arr.phase == "excite"
    return arr


def _trim(v: np.ndarray, phase: np.ndarray) -> float:
    m = phase == "settle"
    x = v[m] if m.any() else v
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else 0.0


def _window(phase: np.ndarray, t: np.ndarray, skip_s: float = 0.0) -> np.ndarray:
    exc = phase == "excite"
    if not exc.any():
        return exc
    first, last = np.flatnonzero(exc)[[0, -1]]
    win = exc.copy()
    tail = (t > t[last]) & (t <= t[last] + TAIL_S) & (phase == "recover")
    win |= tail
    if skip_s > 0.0:
        win &= t >= t[first] + skip_s
    return win


def _rate_data(out: LogIdentData, tables: Any, metadata: Mapping[str, Mapping[str, str]],
               has_excite: bool, skip_s: float = 0.0) -> LogIdentData:
    arrays = {k: _uniform(v, out.rate_hz) for k, v in identification_arrays(
        tables, axes=[s[0] for s in _RATE_SRC.values()], metadata=metadata).items()}
    for ax, (src, yname, state) in _RATE_SRC.items():
        arr = arrays.get(src)
        if arr is None:
            continue
        if has_excite:
            win = _window(arr.phase, arr.t, skip_s)
        else:  # any flight that streamed rate setpoints: the whole experiment
            win = np.isin(arr.phase, ["settle", "excite", "recover"])
        if not np.any(win):
            win = np.ones(len(arr.t), bool)
        j = arr.y_names.index(yname)
        y = arr.y[:, j][win]
        u = arr.u[win]
        ok = np.isfinite(y) & np.isfinite(u)
        if ok.sum() < 16:
            continue
        first = np.flatnonzero(ok)[0]
        sl = slice(first, None)
        y, u = y[sl], u[sl]
        y = np.interp(np.arange(len(y)), np.flatnonzero(np.isfinite(y)), y[np.isfinite(y)])
        t = arr.t[win][sl]
        out.data[ax] = AxisData(ax, t - t[0], u - np.median(u), {state: y - np.median(u)},
                                float(arr.Ts), source=str(out.path), input_name=arr.input_name)
    out.input_source = "command"
    return out
