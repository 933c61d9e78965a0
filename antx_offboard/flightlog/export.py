"""``log export``: CSV (one file per channel) and MAT (scipy.io.savemat) from a flight log.

CSV: ``<out>/<channel>.csv`` with ``time_s`` (log time in seconds from flight start),
``log_time_ns``, ``publish_time_ns``, ``sequence`` and the flattened fields prefixed by the
channel name (``attitude.roll_rad``, ``controller.integrators.roll``). Floats are written with
``repr`` (round-trip exact).

MAT: ``<out>/<stem>.mat`` with one struct per channel (MATLAB-valid names, column vectors,
string columns as char matrices, one row per sample: ``cellstr(d.status.mode)``), ``ident.<axis>`` identification-ready arrays, ``meta`` (the metadata
records), ``info`` and ``flight_summary``. MATLAB::

    d = load('20261213T121500Z_long_sweep.mat');
    id = d.ident.longitudinal;
    data = iddata(id.y_delta, id.u_delta, id.Ts);   % or id.y / id.u with their trims

Identification arrays (``identification_arrays``) are aligned on the ``/command`` ticks: the input
is the command sent on the axis's actuator channel (controller output + injection, i.e. the
model's delta before trim removal), each output is the latest telemetry sample received at or
before the tick (nearest previous). ``t`` is the controller time (``/command.t_s``, the vehicle
clock in lockstep) from the first tick.

``--resample HZ``: periodic channels are linearly interpolated (numbers) or held (other types)
on the grid ``t0 + k / HZ`` inside each channel's own time span (no extrapolation); event
channels (phase, safety events, summary) are kept as they are.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError, UsageError
from .axes import AXES, excited_axes
from .reader import FlightLogReader, open_log
from .schemas import (
    COMMAND,
    PHASE,
    RAW_TOPICS,
    SCHEMAS,
    SUMMARY,
    TopicKind,
    channel_name,
)
from .tables import Table, Tables, read_tables

__all__ = [
    "ExportResult",
    "IdentArrays",
    "export_csv",
    "export_log",
    "export_mat",
    "identification_arrays",
    "matlab_name",
    "resample_tables",
    "resolve_topics",
]

_MATLAB_KEYWORDS = {
    "break", "case", "catch", "classdef", "continue", "else", "elseif", "end", "for", "function",
    "global", "if", "otherwise", "parfor", "persistent", "return", "spmd", "switch", "try",
    "while",
}


def matlab_name(name: str, taken: set[str] | None = None) -> str:
    """A MATLAB-valid identifier (letter first, [A-Za-z0-9_], <= 63 chars, not a keyword),
    unique within ``taken`` (which is updated)."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name)
    s = re.sub(r"_+", "_", s).strip("_") or "x"
    if not s[0].isalpha():
        s = "x" + s
    if s in _MATLAB_KEYWORDS:
        s += "_"
    s = s[:63]
    if taken is not None:
        base, k = s, 2
        while s in taken:
            suffix = f"_{k}"
            s = base[: 63 - len(suffix)] + suffix
            k += 1
        taken.add(s)
    return s


# --------------------------------------------------------------------------- topics


def resolve_topics(log: FlightLogReader, requested: Sequence[str] | None,
                   include_raw: bool = False) -> list[str]:
    """Map ``--topics`` (full topic or channel name: ``/vehicle/attitude`` or ``attitude``) to
    topics in the log. Unknown -> ``LogError`` listing the log's topics. Default: every topic
    with messages except raw MAVLink (unless ``include_raw``)."""
    present = log.topics
    if not requested:
        return [t for t in present if include_raw or t not in RAW_TOPICS]
    by_name = {channel_name(t): t for t in present}
    out: list[str] = []
    for r in requested:
        t = r if r in present else by_name.get(r) or by_name.get(r.strip("/"))
        if t is None and ("/" + r.strip("/")) in present:
            t = "/" + r.strip("/")
        if t is None:
            raise LogError(f"{log.path}: unknown topic {r!r} (this log has: {', '.join(present)})")
        if t not in out:
            out.append(t)
    return out


# --------------------------------------------------------------------------- resampling


def _is_float(a: np.ndarray) -> bool:
    return a.dtype.kind == "f"


def _grid(t0_ns: int, first: int, last: int, hz: float) -> np.ndarray:
    step = 1e9 / hz
    k0 = math.ceil((first - t0_ns) / step - 1e-9)
    k1 = math.floor((last - t0_ns) / step + 1e-9)
    if k1 < k0:
        return np.zeros(0, dtype=np.int64)
    # integer ns: offsets from t0 in float64 are exact enough, absolute ns (~1.8e18) are not
    return np.int64(t0_ns) + np.round(np.arange(k0, k1 + 1) * step).astype(np.int64)


def _resample_table(t: Table, t0_ns: int, hz: float) -> Table:
    if len(t) < 2:
        return t
    lt = t.log_time_ns
    g = _grid(t0_ns, int(lt[0]), int(lt[-1]), hz)
    x = (lt - lt[0]).astype(np.float64)
    xg = (g - lt[0]).astype(np.float64)
    prev = np.clip(np.searchsorted(lt, g, side="right") - 1, 0, len(t) - 1)
    cols = {}
    for k, v in t.columns.items():
        cols[k] = np.interp(xg, x, v) if _is_float(v) else v[prev]
    p0 = t.publish_time_ns[0]
    pt = p0 + np.round(np.interp(xg, x, (t.publish_time_ns - p0).astype(np.float64))).astype(np.int64)
    return Table(t.topic, t.name, g, pt, t.sequence[prev], cols)


def resample_tables(tables: Tables, hz: float) -> Tables:
    """Uniformly resampled copy (see module doc); ``hz`` > 0."""
    if not (hz > 0 and math.isfinite(hz)):
        raise UsageError(f"--resample must be a positive rate in Hz, got {hz}")
    out = {}
    for topic, t in tables.tables.items():
        s = SCHEMAS.get(topic)
        periodic = s is None or s.kind is TopicKind.PERIODIC
        out[topic] = _resample_table(t, tables.t0_ns, hz) if periodic else t
    return Tables(tables.t0_ns, out)


# --------------------------------------------------------------------------- identification


@dataclass
class IdentArrays:
    """Identification-ready arrays of one axis (column vectors, one row per /command tick)."""

    axis: str
    input_name: str  #: /command field (pitch|roll|yaw|thrust)
    model_input: str  #: model input name (delta_long ...)
    output_stage: str  #: rates|torque
    input_unit: str
    t: np.ndarray  #: controller time from the first tick [s]
    time_s: np.ndarray  #: log time from flight start [s]
    log_time_ns: np.ndarray
    u: np.ndarray  #: command sent on the channel (controller + injection)
    injection: np.ndarray  #: excitation part of u
    u_trim: float  #: median of u before the excitation (settle phase)
    y: np.ndarray  #: outputs, n x k, columns in ``y_names`` order (model state order)
    y_names: list[str]
    y_trim: np.ndarray
    phase: np.ndarray  #: phase name per tick (object array of str)
    excite: np.ndarray  #: True during the excite phase
    Ts: float  #: median tick period [s]
    outputs: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def u_delta(self) -> np.ndarray:
        return self.u - self.u_trim

    @property
    def y_delta(self) -> np.ndarray:
        return self.y - self.y_trim


def _phase_at(tables: Tables, times_ns: np.ndarray) -> np.ndarray:
    out = np.empty(len(times_ns), dtype=object)
    out[:] = [""] * len(times_ns)
    ph = tables.get(PHASE)
    if ph is None or not len(ph) or ph.get("phase") is None:
        return out
    idx = np.searchsorted(ph.log_time_ns, times_ns, side="right") - 1
    names = np.array([str(p).lower() for p in ph.columns["phase"]], dtype=object)
    ok = idx >= 0
    out[ok] = names[idx[ok]]
    return out


def _aligned(tables: Tables, topic: str, fieldname: str, times_ns: np.ndarray) -> np.ndarray:
    t = tables.get(topic)
    if t is None or not len(t):
        return np.full(len(times_ns), np.nan)
    v = t.float(fieldname)
    if v is None:
        return np.full(len(times_ns), np.nan)
    idx = np.searchsorted(t.log_time_ns, times_ns, side="right") - 1
    out = np.full(len(times_ns), np.nan)
    ok = idx >= 0
    out[ok] = v[idx[ok]]
    return out


def _trim(values: np.ndarray, phase: np.ndarray) -> float:
    mask = phase == "settle"
    if not mask.any():
        exc = np.flatnonzero(phase == "excite")
        mask = np.zeros(len(values), bool)
        if exc.size:
            mask[: exc[0]] = True
    v = values[mask] if mask.any() else values
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else 0.0


def identification_arrays(tables: Tables, axes: Iterable[str] | None = None,
                          metadata: Mapping[str, Mapping[str, str]] | None = None,
                          resample_hz: float | None = None, log: object = None
                          ) -> dict[str, IdentArrays]:
    """Per-axis identification arrays (module doc). ``axes`` default: the excited ones
    (``log``: the log's path, for :func:`~antx_offboard.flightlog.axes.excited_axes`' warning)."""
    cmd = tables.get(COMMAND)
    if cmd is None or not len(cmd):
        return {}
    names = list(axes) if axes is not None else excited_axes(tables, metadata, log)
    lt = cmd.log_time_ns
    tc = cmd.float("t_s")
    if tc is None or not np.all(np.isfinite(tc)):
        tc = (lt - lt[0]).astype(np.float64) / 1e9
    t = tc - tc[0]
    stage_col = cmd.get("output")
    stage = str(stage_col[0]) if stage_col is not None and len(stage_col) else "rates"
    phase = _phase_at(tables, lt)
    time_s = (lt - tables.t0_ns).astype(np.float64) / 1e9
    out: dict[str, IdentArrays] = {}
    for name in names:
        spec = AXES[name]
        u = cmd.float(spec.input)
        if u is None:
            continue
        inj = cmd.float(f"injection_{spec.input}")
        inj = np.zeros(len(u)) if inj is None else inj
        ys = []
        for o in spec.outputs:
            y = _aligned(tables, o.topic, o.field, lt)
            if o.angle and o.state == "psi":
                ok = np.isfinite(y)
                y[ok] = np.unwrap(y[ok])
            ys.append(y)
        y_mat = np.column_stack(ys)
        t_a, time_a, lt_a, ph_a, u_a, inj_a = t, time_s, lt, phase, u, inj
        if resample_hz:
            if not (resample_hz > 0 and math.isfinite(resample_hz)):
                raise UsageError(f"--resample must be a positive rate in Hz, got {resample_hz}")
            tg = np.arange(0.0, t[-1] + 1e-12, 1.0 / resample_hz)
            prev = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, len(t) - 1)
            u_a, inj_a, ph_a = u[prev], inj[prev], phase[prev]
            y_mat = np.column_stack([np.interp(tg, t, y_mat[:, j]) for j in range(y_mat.shape[1])])
            time_a = np.interp(tg, t, time_s)
            lt_a = lt[0] + np.round(np.interp(tg, t, (lt - lt[0]).astype(np.float64))).astype(np.int64)
            t_a = tg
        ts = float(np.median(np.diff(t_a))) if len(t_a) > 1 else float("nan")
        y_trim = np.array([_trim(y_mat[:, j], ph_a) for j in range(y_mat.shape[1])])
        unit = "normalized thrust [0, 1]" if spec.input == "thrust" else (
            "rad/s (rate setpoint)" if stage == "rates" else "normalized torque [-1, 1]")
        out[name] = IdentArrays(
            axis=name, input_name=spec.input, model_input=spec.model_input, output_stage=stage,
            input_unit=unit, t=t_a, time_s=time_a, log_time_ns=lt_a, u=u_a, injection=inj_a,
            u_trim=_trim(u_a, ph_a), y=y_mat, y_names=[o.name for o in spec.outputs],
            y_trim=y_trim, phase=ph_a, excite=ph_a == "excite", Ts=ts,
            outputs={o.name: y_mat[:, j] for j, o in enumerate(spec.outputs)},
        )
    return out


# --------------------------------------------------------------------------- CSV


_NEEDS_QUOTES = re.compile(r'[",\r\n]')


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    t = v if isinstance(v, str) else str(v)
    if _NEEDS_QUOTES.search(t):
        return '"' + t.replace('"', '""') + '"'
    return t


def _csv_strings(a: np.ndarray) -> list[str]:
    """One column as CSV cells. Floats by ``repr`` (shortest round-trip form; ~3x faster than
    letting the csv module format them), strings quoted only when needed (RFC 4180)."""
    if a.dtype.kind == "f":
        return list(map(repr, a.tolist()))
    if a.dtype.kind in "biu":
        return list(map(str, a.tolist()))
    return [_csv_cell(v) for v in a]


def export_csv(tables: Tables, out_dir: str | os.PathLike[str]) -> list[Path]:
    """One ``<channel>.csv`` per table in ``out_dir`` (created). Returns the files written."""
    d = Path(out_dir)
    _mkdir(d)
    paths = []
    for t in tables:
        p = d / f"{t.name}.csv"
        header = ["time_s", "log_time_ns", "publish_time_ns", "sequence"] + [
            _csv_cell(f"{t.name}.{k}") for k in t.columns]
        cols = [_csv_strings(t.time_s(tables.t0_ns)), _csv_strings(t.log_time_ns),
                _csv_strings(t.publish_time_ns), _csv_strings(t.sequence)]
        cols += [_csv_strings(v) for v in t.columns.values()]
        try:
            with open(p, "w", newline="") as f:
                f.write(",".join(header) + "\n")
                for start in range(0, len(t), 65536):  # bounded memory per write
                    rows = zip(*(c[start:start + 65536] for c in cols))
                    f.write("\n".join(map(",".join, rows)))
                    f.write("\n")
        except OSError as exc:
            raise LogError(f"{p}: cannot write ({exc.strerror})") from None
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- MAT


def _col(a: np.ndarray) -> np.ndarray:
    """Column vector; strings become a char matrix (one space-padded row per sample, MATLAB
    ``cellstr`` turns it into a cell array) - one array, so savemat stays fast."""
    if a.dtype == object:
        strs = ["" if v is None else str(v) for v in a]
        return np.array(strs, dtype=f"<U{max(1, max(map(len, strs), default=1))}")
    return a.reshape(-1, 1)


def _mat_value(v: Any) -> Any:
    """Python -> savemat-friendly (dicts as structs with valid names, None as [])."""
    if isinstance(v, Mapping):
        taken: set[str] = set()
        return {matlab_name(str(k), taken): _mat_value(x) for k, x in v.items()}
    if v is None:
        return np.zeros((0, 0))
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, Mapping) for x in v):
            arr = np.empty((len(v), 1), dtype=object)
            arr[:, 0] = [_mat_value(x) for x in v]
            return arr
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return np.array(v, dtype=np.float64).reshape(-1, 1)
        arr = np.empty((len(v), 1), dtype=object)
        arr[:, 0] = [_mat_value(x) if not isinstance(x, str) else x for x in v]
        return arr
    return v


def _ident_struct(a: IdentArrays) -> dict[str, Any]:
    names = np.empty((1, len(a.y_names)), dtype=object)
    names[0, :] = a.y_names
    s: dict[str, Any] = {
        "axis": a.axis, "input_name": a.input_name, "model_input": a.model_input,
        "output_stage": a.output_stage, "input_unit": a.input_unit, "Ts": a.Ts,
        "t": _col(a.t), "time_s": _col(a.time_s), "log_time_ns": _col(a.log_time_ns),
        "u": _col(a.u), "injection": _col(a.injection), "u_trim": a.u_trim,
        "u_delta": _col(a.u_delta), "y": a.y, "y_names": names,
        "y_trim": a.y_trim.reshape(1, -1), "y_delta": a.y_delta,
        "phase": _col(a.phase), "excite": _col(a.excite),
    }
    for k, v in a.outputs.items():
        s[matlab_name(k)] = _col(v)
    return s


def export_mat(tables: Tables, out_path: str | os.PathLike[str], *,
               ident: Mapping[str, IdentArrays] | None = None,
               metadata: Mapping[str, Mapping[str, str]] | None = None,
               info: Mapping[str, Any] | None = None,
               summary: Mapping[str, Any] | None = None) -> Path:
    """Write the MAT file (module doc)."""
    from scipy.io import savemat

    p = Path(out_path)
    _mkdir(p.parent)
    mdict: dict[str, Any] = {}
    taken = {"ident", "meta", "info", "flight_summary"}
    for t in tables:
        if t.topic == SUMMARY:
            continue
        fields_taken: set[str] = set()
        s: dict[str, Any] = {
            matlab_name("time_s", fields_taken): _col(t.time_s(tables.t0_ns)),
            matlab_name("log_time_ns", fields_taken): _col(t.log_time_ns),
            matlab_name("publish_time_ns", fields_taken): _col(t.publish_time_ns),
            matlab_name("sequence", fields_taken): _col(t.sequence),
        }
        for k, v in t.columns.items():
            s[matlab_name(k, fields_taken)] = _col(v)
        mdict[matlab_name(t.name, taken)] = s
    mdict["ident"] = {k: _ident_struct(v) for k, v in (ident or {}).items()}
    mdict["meta"] = _mat_value(dict(metadata or {}))
    mdict["info"] = _mat_value(dict(info or {}))
    if summary is not None:
        mdict["flight_summary"] = _mat_value(dict(summary))
    try:
        savemat(p, mdict, oned_as="column", long_field_names=True)
    except OSError as exc:
        raise LogError(f"{p}: cannot write ({exc.strerror})") from None
    return p


# --------------------------------------------------------------------------- entry point


@dataclass(frozen=True)
class ExportResult:
    files: list[Path]
    topics: list[str]
    truncated: bool
    ident_axes: list[str]


def _mkdir(d: Path) -> None:
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{d}: cannot create output directory ({exc.strerror})") from None


def default_out_dir(path: str | os.PathLike[str]) -> Path:
    """``logs/<flight>.mcap`` -> ``logs/<flight>/`` (exports and plots of one flight)."""
    p = Path(path)
    return p.parent / p.stem


def export_log(path: str | os.PathLike[str], fmt: str, out_dir: str | os.PathLike[str] | None = None,
               topics: Sequence[str] | None = None, resample_hz: float | None = None
               ) -> ExportResult:
    """Export a log file as ``csv`` or ``mat`` into ``out_dir`` (default ``default_out_dir``)."""
    if fmt not in ("csv", "mat"):
        raise UsageError(f"--format must be csv or mat, got {fmt!r}")
    if resample_hz is not None and not (resample_hz > 0 and math.isfinite(resample_hz)):
        raise UsageError(f"--resample must be a positive rate in Hz, got {resample_hz}")
    out = Path(out_dir) if out_dir is not None else default_out_dir(path)
    with open_log(path) as log:
        selected = resolve_topics(log, topics)
        if not selected:
            raise LogError(f"{log.path}: no messages to export"
                           + (" (file is truncated)" if log.truncated else ""))
        need = set(selected)
        if fmt == "mat":
            need |= {t for t in log.topics if t not in RAW_TOPICS}  # ident needs telemetry
        tables = read_tables(log, need)
        metadata = dict(log.metadata)
        summary_msg = tables.get(SUMMARY)
        truncated = log.truncated
        info = {
            "file": str(log.path), "t0_ns": np.int64(tables.t0_ns), "truncated": truncated,
            "experiment": _experiment(metadata, tables),
            "start_time_utc": metadata.get("flightlog", {}).get("start_time_utc", ""),
            "topics": list(selected), "resample_hz": float(resample_hz or 0.0),
        }
    ident_src = tables
    summary = None
    if summary_msg is not None and len(summary_msg):
        with open_log(path) as log:
            last = log.last_message(SUMMARY)
            summary = last.data if last is not None else None
    if resample_hz:
        tables = resample_tables(tables, resample_hz)
    chosen = Tables(tables.t0_ns, {t: tables[t] for t in selected if t in tables})
    if fmt == "csv":
        files = export_csv(chosen, out)
        return ExportResult(files, selected, truncated, [])
    ident = identification_arrays(ident_src, metadata=metadata, resample_hz=resample_hz,
                                  log=path)
    p = export_mat(chosen, out / f"{Path(path).stem}.mat", ident=ident, metadata=metadata,
                   info=info, summary=summary)
    return ExportResult([p], selected, truncated, list(ident))


def _experiment(metadata: Mapping[str, Mapping[str, str]], tables: Tables) -> str:
    rec = metadata.get("experiment") or {}
    if rec.get("name"):
        return rec["name"]
    ph = tables.get(PHASE)
    if ph is not None and len(ph) and ph.get("experiment") is not None:
        return str(ph.columns["experiment"][0])
    return ""
