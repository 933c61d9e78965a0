"""Output of ``antx-offboard identify``: the tables (like the thesis's Tables 1-4), the JSON
document, and the ``--report DIR`` PNG plots and Markdown summary (matplotlib, Agg)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UsageError
from ..ident import AxisResult, OutputFit

__all__ = ["fit_dict", "format_tables", "result_json", "write_report"]

_TITLES = {"longitudinal": "Longitudinal (frequency domain)",
           "lateral": "Lateral (frequency domain)",
           "directional": "Directional (time domain)", "vertical": "Vertical (time domain)",
           "roll": "Rate loop roll", "pitch": "Rate loop pitch", "yaw": "Rate loop yaw"}


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def fit_dict(fit: Mapping[str, OutputFit]) -> dict[str, dict[str, float | None]]:
    return {k: {"vaf_pct": _num(round(f.vaf_pct, 4)), "nrmse": _num(round(f.nrmse, 6))}
            for k, f in fit.items()}


def _param_name(res: AxisResult, k: str) -> str:
    return f"rate_loop.{res.axis}.{k}" if res.axis in ("roll", "pitch", "yaw") else k


def result_json(results: Mapping[str, AxisResult],
                validation: Mapping[str, Mapping[str, OutputFit]],
                model_file: str | None) -> dict[str, Any]:
    """``axis``, ``parameters`` {name: {value, unit, sigma_pct}}, ``fit`` {output: {vaf_pct,
    nrmse}}, ``validation`` (when given), ``band_hz``, ``model_file``; one axis: ``axis`` is
    its name and ``band_hz`` a pair (null in the time domain); several: a list and a mapping
    per axis. ``axes`` has the details per axis (method, log, flagged, input dynamics)."""
    params: dict[str, Any] = {}
    fit: dict[str, Any] = {}
    val: dict[str, Any] = {}
    bands: dict[str, Any] = {}
    details: dict[str, Any] = {}
    for ax, r in results.items():
        for k, e in r.parameters.items():
            params[_param_name(r, k)] = {"value": e.value, "unit": e.unit,
                                         "sigma_pct": _num(e.sigma_pct), "flagged": e.flagged,
                                         "fixed": e.fixed}
        key = (lambda o, ax=ax: f"{ax}.{o}") if ax in ("roll", "pitch", "yaw") else (lambda o: o)
        fit.update({key(o): v for o, v in fit_dict(r.fit).items()})
        if ax in validation:
            val.update({key(o): v for o, v in fit_dict(validation[ax]).items()})
        bands[ax] = list(r.band_hz) if r.band_hz else None
        details[ax] = {
            "method": r.method, "outputs": list(r.outputs), "samples": r.n_samples,
            "duration_s": r.duration_s, "flagged": r.flagged, "refit": r.refit,
            "extra": {k: {"value": e.value, "unit": e.unit, "sigma_pct": _num(e.sigma_pct)}
                      for k, e in r.extra.items()},
            "coherence_mean": dict(r.coherence_mean),
        }
    one = len(results) == 1
    out: dict[str, Any] = {
        "axis": next(iter(results)) if one else list(results),
        "parameters": params,
        "fit": fit,
    }
    if val:
        out["validation"] = val
    out["band_hz"] = next(iter(bands.values())) if one else bands
    out["model_file"] = model_file
    out["axes"] = details
    return out


def _fmt(v: float) -> str:
    if v == 0.0:
        return "0"
    a = abs(v)
    return f"{v:.5g}" if 1e-3 <= a < 1e5 else f"{v:.4e}"


def format_tables(results: Mapping[str, AxisResult],
                  validation: Mapping[str, Mapping[str, OutputFit]],
                  logs: Mapping[str, str], val_logs: Mapping[str, str]) -> str:
    """Plain-text tables, one per axis: parameter, value, unit, sigma % (flag marks)."""
    lines: list[str] = []
    for ax, r in results.items():
        lines.append(f"{_TITLES.get(ax, ax)}  -  {Path(logs[ax]).name}")
        band = (f"band {r.band_hz[0]:.2f}-{r.band_hz[1]:.2f} Hz, " if r.band_hz else "")
        lines.append(f"  {band}{r.duration_s:.1f} s, {r.n_samples} samples, outputs "
                     f"{', '.join(r.outputs)}")
        lines.append(f"  {'Parameter':<10} {'Value':>12}  {'Unit':<12} {'sigma %':>9}")
        for k, e in r.parameters.items():
            s = "fixed" if e.fixed else (f"{e.sigma_pct:9.3f}" if math.isfinite(e.sigma_pct)
                                         else "      inf")
            mark = "  <- sigma above " + f"{r.sigma_threshold_pct:g} %" if e.flagged else ""
            lines.append(f"  {k:<10} {_fmt(e.value):>12}  {e.unit:<12} {s:>9}{mark}")
        for k, e in r.extra.items():
            if k in ("delay_s", "tau_act_s"):
                s = "fixed" if e.fixed else f"{e.sigma_pct:9.3f}"
                lines.append(f"  {k:<10} {_fmt(e.value):>12}  {e.unit:<12} {s:>9}"
                             "  (input dynamics)")
        fits = ", ".join(f"{o}: VAF {f.vaf_pct:.2f} %, NRMSE {f.nrmse:.4f}"
                         for o, f in r.fit.items())
        lines.append(f"  fit        {fits}")
        if ax in validation:
            v = ", ".join(f"{o}: VAF {f.vaf_pct:.2f} %, NRMSE {f.nrmse:.4f}"
                          for o, f in validation[ax].items())
            lines.append(f"  validation {v}  ({Path(val_logs[ax]).name})")
        if r.refit:
            lines.append("  flagged parameters fixed at zero and re-estimated")
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- report


def _freq_figure(r: AxisResult) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 2.6 * 3 * max(1, len(r.freq)) / 2 + 1.0))
    n = len(r.freq)
    axs = fig.subplots(3, n, squeeze=False, sharex=True)
    for j, (o, fr) in enumerate(r.freq.items()):
        f = fr.f_hz
        with np.errstate(divide="ignore"):
            axs[0, j].semilogx(f, 20 * np.log10(np.abs(fr.measured)), ".", ms=2, label="measured")
            axs[0, j].semilogx(f, 20 * np.log10(np.abs(fr.model)), "-", label="model")
        axs[1, j].semilogx(f, np.degrees(np.unwrap(np.angle(fr.measured))), ".", ms=2)
        axs[1, j].semilogx(f, np.degrees(np.unwrap(np.angle(fr.model))), "-")
        axs[2, j].semilogx(f, fr.coherence, "-")
        axs[2, j].semilogx(f[~fr.used], fr.coherence[~fr.used], "x", ms=3, label="not used")
        axs[0, j].set_title(f"{o} / delta")
        axs[0, j].set_ylabel("magnitude [dB]")
        axs[1, j].set_ylabel("phase [deg]")
        axs[2, j].set_ylabel("coherence²")
        axs[2, j].set_ylim(0, 1.05)
        axs[2, j].set_xlabel("frequency [Hz]")
        axs[0, j].legend(fontsize=7)
        for a in axs[:, j]:
            a.grid(True, which="both", alpha=0.3)
    fig.suptitle(_TITLES.get(r.axis, r.axis))
    fig.tight_layout()
    return fig


def _time_figure(r: AxisResult, title: str) -> Any:
    from matplotlib.figure import Figure

    th = r.time
    assert th is not None
    n = len(th.measured) + 1
    fig = Figure(figsize=(8.0, 1.9 * n + 0.8))
    axs = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    axs[0].plot(th.t, th.u, lw=0.6)
    axs[0].set_ylabel("input")
    for a, (o, y) in zip(axs[1:], th.measured.items(), strict=True):
        a.plot(th.t, y, lw=0.6, label="measured")
        a.plot(th.t, th.model[o], lw=0.8, label="model")
        a.set_ylabel(o)
        a.legend(fontsize=7, loc="upper right")
    for a in axs:
        a.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time in the window [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def write_report(out_dir: Path, results: Mapping[str, AxisResult],
                 validation: Mapping[str, Mapping[str, OutputFit]], logs: Mapping[str, str],
                 val_logs: Mapping[str, str], model_file: str | None) -> list[Path]:
    """PNG plots (frequency responses with coherence for long/lat, time histories for every
    axis) and ``identification.md`` in ``out_dir``. Returns the files written."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--report {out_dir}: cannot create ({exc.strerror})") from None
    files: list[Path] = []
    md = ["# Identification report", ""]
    if model_file:
        md += [f"Model file: `{model_file}`", ""]
    for ax, r in results.items():
        md += [f"## {_TITLES.get(ax, ax)}", "", f"Log: `{logs[ax]}`", ""]
        if r.band_hz:
            md += [f"Band: {r.band_hz[0]:.2f}-{r.band_hz[1]:.2f} Hz", ""]
        md += ["| Parameter | Value | Unit | σ % |", "|---|---:|---|---:|"]
        for k, e in r.parameters.items():
            s = "fixed" if e.fixed else (f"{e.sigma_pct:.3f}" if math.isfinite(e.sigma_pct)
                                         else "inf")
            md.append(f"| {k}{' (flagged)' if e.flagged else ''} | {_fmt(e.value)} | {e.unit} "
                      f"| {s} |")
        for k, e in r.extra.items():
            if k in ("delay_s", "tau_act_s"):
                md.append(f"| {k} (input dynamics) | {_fmt(e.value)} | s | "
                          f"{'fixed' if e.fixed else f'{e.sigma_pct:.3f}'} |")
        md += ["", "| Output | VAF % | NRMSE |" + (" validation VAF % | validation NRMSE |"
                                                    if ax in validation else ""),
               "|---|---:|---:|" + ("---:|---:|" if ax in validation else "")]
        for o, f in r.fit.items():
            row = f"| {o} | {f.vaf_pct:.2f} | {f.nrmse:.4f} |"
            if ax in validation and o in validation[ax]:
                v = validation[ax][o]
                row += f" {v.vaf_pct:.2f} | {v.nrmse:.4f} |"
            md.append(row)
        md.append("")
        figs = []
        if r.freq:
            figs.append((f"{ax}_frequency.png", _freq_figure(r)))
        if r.time is not None:
            title = _TITLES.get(ax, ax) + (" (band-limited to the fit band)" if r.freq else "")
            figs.append((f"{ax}_time.png", _time_figure(r, title)))
        for name, fig in figs:
            p = out_dir / name
            try:
                fig.savefig(p, dpi=110)
            except OSError as exc:
                raise UsageError(f"--report {p}: cannot write ({exc.strerror})") from None
            files.append(p)
            md += [f"![{name}]({name})", ""]
    p = out_dir / "identification.md"
    try:
        p.write_text("\n".join(md))
    except OSError as exc:
        raise UsageError(f"--report {p}: cannot write ({exc.strerror})") from None
    files.append(p)
    return files
