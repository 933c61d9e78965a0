"""``log plot``: PNG figures of a flight, like the thesis's Figures 2-10 (matplotlib, Agg).

Per plotted axis (the excited ones, or all four when nothing was excited) one figure
``<axis>.png`` with, top to bottom: reference command vs filtered command vs measured response
for each tracked variable, the excitation signal, and the control input sent on the axis's
channel (total and the injection part). Experiment phases are shaded, safety events are vertical
red lines. For sweeps and PRBS also ``<axis>_frequency.png``: Welch PSDs of the input and the
outputs over the excite phase and the input/output coherence. ``overview.png``: loop rate and
latency, link receive rate, battery and mode.

Angles in degrees, rates in deg/s at this edge (labels say so); time is the log time in seconds
from the flight start.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError
from .axes import AXES, excited_axes, experiment_record
from .export import default_out_dir, identification_arrays
from .reader import open_log
from .schemas import (
    ATTITUDE,
    COMMAND,
    CONTROLLER,
    EXCITATION,
    LINK_STATS,
    LOCAL_POSITION,
    LOOP_STATS,
    PHASE,
    REFERENCE,
    SAFETY_EVENT,
    STATUS,
)
from .tables import Tables, read_tables

__all__ = ["AXIS_PANELS", "PlotResult", "make_figures", "plot_log"]

_DEG = 180.0 / math.pi
_PHASE_COLORS = {"settle": "#4c72b0", "excite": "#dd8452", "recover": "#55a868",
                 "done": "#8c8c8c", "aborted": "#c44e52", "idle": "#cccccc"}


@dataclass(frozen=True)
class Line:
    topic: str
    field: str
    label: str
    style: str = "-"
    scale: float = 1.0
    unwrap: bool = False


@dataclass(frozen=True)
class Panel:
    ylabel: str
    lines: tuple[Line, ...]


def _cmd_lines(ch: str) -> tuple[Line, ...]:
    return (Line(COMMAND, ch, f"{ch} command sent"),
            Line(COMMAND, f"injection_{ch}", f"{ch} injection", "--"))


def _ref_panel(label: str, ref: str, filt: str, meas_topic: str, meas: str, scale: float = 1.0,
               unwrap: bool = False) -> Panel:
    return Panel(label, (
        Line(REFERENCE, ref, "command", ":", scale, unwrap),
        Line(REFERENCE, filt, "filtered command", "--", scale, unwrap),
        Line(meas_topic, meas, "measured", "-", scale, unwrap),
    ))


_EXC = Panel("excitation", (Line(EXCITATION, "value", "excitation"),))

#: axis -> panels, top to bottom (the figure has exactly this many axes)
AXIS_PANELS: dict[str, tuple[Panel, ...]] = {
    "longitudinal": (
        _ref_panel("u [m/s]", "u_m_s", "u_f_m_s", LOCAL_POSITION, "u_m_s"),
        _ref_panel("pitch θ [deg]", "pitch_rad", "pitch_f_rad", ATTITUDE, "pitch_rad", _DEG),
        Panel("pitch rate q [deg/s]", (Line(ATTITUDE, "q_rad_s", "measured", "-", _DEG),)),
        _EXC,
        Panel("pitch input", _cmd_lines("pitch")),
    ),
    "lateral": (
        _ref_panel("v [m/s]", "v_m_s", "v_f_m_s", LOCAL_POSITION, "v_m_s"),
        _ref_panel("roll φ [deg]", "roll_rad", "roll_f_rad", ATTITUDE, "roll_rad", _DEG),
        Panel("roll rate p [deg/s]", (Line(ATTITUDE, "p_rad_s", "measured", "-", _DEG),)),
        _EXC,
        Panel("roll input", _cmd_lines("roll")),
    ),
    "directional": (
        _ref_panel("yaw ψ [deg]", "yaw_rad", "yaw_f_rad", ATTITUDE, "yaw_rad", _DEG, True),
        Panel("yaw rate r [deg/s]", (
            Line(CONTROLLER, "yaw_rate_cmd_rad_s", "command", "--", _DEG),
            Line(ATTITUDE, "r_rad_s", "measured", "-", _DEG))),
        _EXC,
        Panel("yaw input", _cmd_lines("yaw")),
    ),
    "vertical": (
        _ref_panel("w [m/s] (down)", "w_m_s", "w_f_m_s", LOCAL_POSITION, "w_m_s"),
        Panel("height -z [m]", (Line(LOCAL_POSITION, "z_m", "measured", "-", -1.0),)),
        _EXC,
        Panel("thrust input [0, 1]", _cmd_lines("thrust")),
    ),
}

_RATE_LABEL = {"rates": "[rad/s]", "torque": "[normalized]"}


@dataclass(frozen=True)
class PlotResult:
    files: list[Path]
    axes: list[str]


def _series(tables: Tables, line: Line) -> tuple[np.ndarray, np.ndarray] | None:
    t = tables.get(line.topic)
    if t is None or not len(t):
        return None
    v = t.float(line.field)
    if v is None:
        return None
    v = v * line.scale
    if line.unwrap:
        ok = np.isfinite(v)
        v[ok] = np.unwrap(v[ok], period=360.0 if line.scale == _DEG else 2 * math.pi)
    return _break_gaps(t.time_s(tables.t0_ns), v)


def _break_gaps(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NaN after samples followed by a gap > 10 median periods: no line drawn across a gap in
    the data (a stream that stopped), instead of a straight segment that looks like data."""
    if len(x) < 3:
        return x, y
    d = np.diff(x)
    med = float(np.median(d))
    gaps = np.flatnonzero(d > 10 * med) if med > 0 else np.zeros(0, int)
    if not gaps.size:
        return x, y
    xs = np.insert(x, gaps + 1, x[gaps] + 0.5 * d[gaps])
    ys = np.insert(y.astype(float), gaps + 1, np.nan)
    return xs, ys


def _phases(tables: Tables) -> list[tuple[str, float, float]]:
    ph = tables.get(PHASE)
    if ph is None or not len(ph) or ph.get("phase") is None:
        return []
    t = ph.time_s(tables.t0_ns)
    names = [str(p).lower() for p in ph.columns["phase"]]
    end_candidates = [x.time_s(tables.t0_ns)[-1] for x in tables if len(x)]
    t_end = float(max(end_candidates)) if end_candidates else float(t[-1])
    out: list[tuple[str, float, float]] = []
    for i, name in enumerate(names):
        if out and out[-1][0] == name:
            continue
        if out:
            out[-1] = (out[-1][0], out[-1][1], float(t[i]))
        out.append((name, float(t[i]), t_end))
    return out


def _events(tables: Tables) -> list[tuple[float, str]]:
    ev = tables.get(SAFETY_EVENT)
    if ev is None or not len(ev):
        return []
    kinds = ev.get("kind")
    acts = ev.get("action")
    ts = ev.time_s(tables.t0_ns)
    out = []
    for i in range(len(ev)):
        kind = kinds[i] if kinds is not None else ""
        act = acts[i] if acts is not None else ""
        out.append((float(ts[i]), f"{kind} -> {act}"))
    return out


def _decorate(axs: list[Any], phases: list[tuple[str, float, float]],
              events: list[tuple[float, str]]) -> None:
    from matplotlib.patches import Patch

    for ax in axs:
        for name, a, b in phases:
            ax.axvspan(a, b, color=_PHASE_COLORS.get(name, "#dddddd"), alpha=0.12, lw=0)
        for t, _ in events:
            ax.axvline(t, color="red", ls="--", lw=1.0)
        ax.grid(True, alpha=0.3)
    if axs and events:
        top = axs[0]
        for t, label in events:
            top.annotate(label, (t, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                         va="top", ha="right", fontsize=7, color="red")
    if axs and phases:
        seen = dict.fromkeys(n for n, _, _ in phases)
        handles = [Patch(color=_PHASE_COLORS.get(n, "#dddddd"), alpha=0.3, label=n) for n in seen]
        axs[-1].legend(handles=handles, loc="lower right", fontsize=7, ncol=len(handles),
                       title="phase", title_fontsize=7)


def _axis_figure(tables: Tables, axis: str, title: str) -> Any:
    from matplotlib.figure import Figure

    panels = AXIS_PANELS[axis]
    fig = Figure(figsize=(11, 2.2 * len(panels) + 0.8))
    axs = list(fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0])
    cmd = tables.get(COMMAND)
    stage = str(cmd.columns["output"][0]) if cmd is not None and len(cmd) and \
        cmd.get("output") is not None else ""
    for ax, panel in zip(axs, panels):
        for line in panel.lines:
            s = _series(tables, line)
            if s is not None and len(s[0]):
                ax.plot(s[0], s[1], line.style, lw=1.0, label=line.label)
        ylabel = panel.ylabel
        if panel.lines[0].topic == COMMAND and AXES[axis].input != "thrust":
            ylabel += " " + _RATE_LABEL.get(stage, "")
        ax.set_ylabel(ylabel)
        if ax.lines:
            ax.legend(loc="upper right", fontsize=7)
    axs[-1].set_xlabel("time since flight start [s]")
    _decorate(axs, _phases(tables), _events(tables))
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _frequency_figure(tables: Tables, axis: str, title: str,
                      metadata: Mapping[str, Mapping[str, str]] | None) -> Any | None:
    from matplotlib.figure import Figure
    from scipy.signal import coherence, welch

    ia = identification_arrays(tables, [axis], metadata).get(axis)
    if ia is None:
        return None
    m = ia.excite if ia.excite.any() else np.ones(len(ia.u), bool)
    if m.sum() < 64 or not (ia.Ts > 0):
        return None
    fs = 1.0 / ia.Ts
    nper = int(min(m.sum(), max(256, 2 ** int(math.log2(max(fs * 4, 64))))))

    def clean(x: np.ndarray) -> np.ndarray:
        x = x[m]
        return np.nan_to_num(x - np.nanmean(x)) if np.isfinite(x).any() else np.zeros(m.sum())

    fig = Figure(figsize=(11, 9))
    axs = list(fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0])
    f_hi = fs / 2
    for name, x in (("input (sent)", ia.u), ("injection", ia.injection)):
        f, pxx = welch(clean(x), fs=fs, nperseg=nper)
        axs[0].semilogy(f[1:], pxx[1:], label=name)
        if name == "injection" and np.max(pxx) > 0:
            band = f[pxx > 1e-4 * np.max(pxx)]  # where the excitation has power
            f_hi = float(min(fs / 2, 3.0 * band[-1])) if band.size else f_hi
    axs[0].set_ylabel(f"input PSD [{ia.input_name}²/Hz]")
    for j, name in enumerate(ia.y_names):
        f, pyy = welch(clean(ia.y[:, j]), fs=fs, nperseg=nper)
        axs[1].semilogy(f[1:], pyy[1:], label=name)
    axs[1].set_ylabel("output PSD [unit²/Hz]")
    for j, name in enumerate(ia.y_names):
        f, cxy = coherence(clean(ia.injection), clean(ia.y[:, j]), fs=fs, nperseg=nper)
        axs[2].plot(f[1:], cxy[1:], label=f"injection -> {name}")
    axs[2].set_ylabel("coherence [-]")
    axs[2].set_ylim(0, 1.05)
    axs[2].set_xlabel("frequency [Hz]")
    for ax in axs:
        ax.set_xscale("log")
        ax.set_xlim(f[1], f_hi)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{title}: frequency content over the excite phase (Welch)")
    fig.tight_layout()
    return fig


def _overview_figure(tables: Tables, title: str) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7))
    axs = list(fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0])
    specs: list[tuple[Any, list[Line], str]] = [
        (axs[0], [Line(LOOP_STATS, "rate_hz", "loop rate")], "loop rate [Hz]"),
        (axs[1], [Line(LOOP_STATS, "latency_ms_p50", "latency p50"),
                  Line(LOOP_STATS, "latency_ms_p99", "latency p99", "--"),
                  Line(LOOP_STATS, "period_jitter_ms_p99", "jitter p99", ":")], "[ms]"),
        (axs[2], [Line(STATUS, "battery_pct", "battery")], "battery [%]"),
    ]
    for ax, lines, ylabel in specs:
        for line in lines:
            s = _series(tables, line)
            if s is not None and len(s[0]):
                ax.plot(s[0], s[1], line.style, marker=".", ms=3, lw=1.0, label=line.label)
        ax.set_ylabel(ylabel)
        if ax.lines:
            ax.legend(loc="upper right", fontsize=7)
    link = _series(tables, Line(LINK_STATS, "rx_rate_hz", "link rx rate"))
    if link is not None and len(link[0]):
        tw = axs[0].twinx()
        tw.plot(link[0], link[1], "C1.-", ms=3, lw=0.8, label="link rx rate")
        tw.set_ylabel("link rx [msg/s]")
    axs[-1].set_xlabel("time since flight start [s]")
    _decorate(axs, _phases(tables), _events(tables))
    fig.suptitle(f"{title}: loop, link, battery")
    fig.tight_layout()
    return fig


def _is_broadband(metadata: Mapping[str, Mapping[str, str]] | None, experiment: str,
                  log: object = None) -> bool:
    kind = str(experiment_record(metadata, log).get("kind") or "").lower()
    name = experiment.lower()
    return kind in ("sweep", "prbs", "chirp") or any(k in name for k in ("sweep", "prbs", "chirp"))


def make_figures(tables: Tables, metadata: Mapping[str, Mapping[str, str]] | None = None,
                 title: str = "flight", log: object = None) -> dict[str, Any]:
    """``name -> matplotlib Figure`` (not saved): ``<axis>``, ``<axis>_frequency``, ``overview``.

    ``log``: the log's path, named in a warning when its experiment record is completed from
    the catalogue (:func:`antx_offboard.flightlog.axes.experiment_record`).
    """
    experiment = ((metadata or {}).get("experiment") or {}).get("name", "") or title
    figs: dict[str, Any] = {}
    for axis in excited_axes(tables, metadata, log) or list(AXES):
        figs[axis] = _axis_figure(tables, axis, f"{title}: {axis}")
        if _is_broadband(metadata, experiment, log):
            f = _frequency_figure(tables, axis, f"{title}: {axis}", metadata)
            if f is not None:
                figs[f"{axis}_frequency"] = f
    figs["overview"] = _overview_figure(tables, title)
    return figs


def plot_log(path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
             dpi: int = 110, on_figure: Callable[[str, Any], None] | None = None) -> PlotResult:
    """Write the PNG figures of a log into ``out_dir`` (default ``logs/<flight>/``)."""
    out = Path(out_dir) if out_dir is not None else default_out_dir(path)
    with open_log(path) as log:
        topics = [t for t in log.topics if not t.startswith("/mavlink/")]
        if not topics:
            raise LogError(f"{log.path}: no messages to plot"
                           + (" (file is truncated)" if log.truncated else ""))
        tables = read_tables(log, topics)
        metadata = dict(log.metadata)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{out}: cannot create output directory ({exc.strerror})") from None
    figs = make_figures(tables, metadata, Path(path).stem, log=path)
    files = []
    for name, fig in figs.items():
        if on_figure is not None:
            on_figure(name, fig)
        p = out / f"{name}.png"
        try:
            fig.savefig(p, dpi=dpi)
        except OSError as exc:
            raise LogError(f"{p}: cannot write ({exc.strerror})") from None
        files.append(p)
    return PlotResult(files, [n for n in figs if n in AXES])
