"""``log info`` and ``log list``: what a flight log holds, also when it was cut short."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..errors import AntxError, LogError
from .reader import FlightLogReader, open_log
from .schemas import LINK_STATS, LOOP_STATS, PHASE, SAFETY_EVENT, STATUS, SUMMARY

__all__ = ["format_info", "format_list", "list_logs", "log_info"]

_EPOCH_2001_NS = 978_307_200 * 10**9


def _utc(ns: int | None) -> str | None:
    if ns is None or ns < _EPOCH_2001_NS:  # not a wall-clock time (monotonic / boot time)
        return None
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _rel(ns: int | None, t0: int | None) -> float | None:
    return None if ns is None or t0 is None else round((ns - t0) / 1e9, 6)


def _experiment_from_name(path: Path) -> str:
    m = re.match(r"^\d{8}T\d{6}Z_(.+?)(-\d+)?$", path.stem)
    return m.group(1) if m else ""


def _start_utc(log: FlightLogReader) -> str | None:
    s = log.metadata.get("flightlog", {}).get("start_time_utc")
    return s or _utc(log.start_time_ns)


def log_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Flight summary of one log as a JSON-able dict (see ``format_info`` for the fields)."""
    with open_log(path) as log:
        t0, t1 = log.start_time_ns, log.end_time_ns
        small = log.scan((PHASE, SAFETY_EVENT, LOOP_STATS, LINK_STATS, SUMMARY, STATUS))
        chans = log.channels  # counted by the scan above: no second pass
        phases: list[dict[str, Any]] = []
        events: list[dict[str, Any]] = []
        last: dict[str, Any] = {}
        for m in small:
            d = m.data if isinstance(m.data, dict) else {}
            if m.topic == PHASE:
                name = str(d.get("phase", ""))
                if not phases or phases[-1]["phase"] != name:
                    phases.append({"phase": name, "start_s": _rel(m.log_time_ns, t0),
                                   "experiment": d.get("experiment")})
            elif m.topic == SAFETY_EVENT:
                events.append({"time_s": _rel(m.log_time_ns, t0), "kind": d.get("kind"),
                               "action": d.get("action"), "value": d.get("value"),
                               "limit": d.get("limit"), "message": d.get("message")})
            else:
                last[m.topic] = d
        summary = last.get(SUMMARY)
        md = log.metadata
        exp_md = md.get("experiment", {})
        experiment = (exp_md.get("name") or (summary or {}).get("experiment")
                      or next((p["experiment"] for p in phases if p.get("experiment")), None)
                      or _experiment_from_name(log.path) or None)
        outcome = (summary or {}).get("outcome") or ("unknown (truncated)" if log.truncated
                                                      else "unknown")
        version = md.get("version") or {}
        sw = (version.get("antx_offboard") or (md.get("software") or {}).get("version")
              or md.get("flightlog", {}).get("antx_offboard_version")
              or log.header_library or None)
        status = last.get(STATUS) or {}
        vehicle = dict(md.get("vehicle", {}))
        for k in ("mode", "armed", "battery_pct"):
            if k in status:
                vehicle[f"last_{k}"] = status[k]
        duration = _rel(t1, t0)
        channels = []
        for topic, c in chans.items():
            span = ((c.last_log_time_ns or 0) - (c.first_log_time_ns or 0)) / 1e9
            rate = (c.message_count - 1) / span if c.message_count > 1 and span > 0 else None
            channels.append({"topic": topic, "schema": c.schema_name,
                             "encoding": c.message_encoding, "messages": c.message_count,
                             "rate_hz": None if rate is None else round(rate, 3),
                             "first_s": _rel(c.first_log_time_ns, t0),
                             "last_s": _rel(c.last_log_time_ns, t0)})
        info: dict[str, Any] = {
            "file": str(log.path),
            "size_bytes": log.size_bytes,
            "complete": log.complete,
            "truncated": log.truncated,
            "valid_bytes": log.valid_bytes,
            "corrupt": log.corrupt,
            "corrupt_chunks": log.corrupt_chunks,
            "start_time_utc": _start_utc(log),
            "duration_s": duration,
            "data_until_s": duration if log.truncated else None,
            "data_until_utc": _utc(t1) if log.truncated else None,
            "first_log_time_ns": t0,
            "last_log_time_ns": t1,
            "experiment": experiment,
            "outcome": outcome,
            "vehicle": vehicle,
            "setup": dict(md.get("flight") or {}),
            "software_version": sw,
            "writer": log.header_library,
            "messages": sum(c["messages"] for c in channels),
            "channels": channels,
            "phases": phases,
            "safety_events": events,
            "loop": last.get(LOOP_STATS) or (summary or {}).get("loop"),
            "link": last.get(LINK_STATS),
            "summary": summary,
            "metadata": sorted(md),
        }
    return info


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def format_info(info: Mapping[str, Any]) -> str:
    """Human-readable ``log info`` text (rich tables rendered to plain text)."""
    from io import StringIO

    from rich.console import Console
    from rich.table import Table

    buf = StringIO()
    con = Console(file=buf, width=120, color_system=None, highlight=False, soft_wrap=True)
    con.print(f"[b]{info['file']}[/b]  ({info['size_bytes'] / 1e6:.2f} MB)")
    if info["truncated"]:
        until = info.get("data_until_s")
        when = f" (t = {until:.3f} s" + (f", {info['data_until_utc']}" if info.get(
            "data_until_utc") else "") + ")" if until is not None else ""
        con.print(f"TRUNCATED: the file ends without a footer; data up to the last complete "
                  f"record{when}, {info['valid_bytes']} of {info['size_bytes']} bytes readable")
    if info.get("corrupt"):
        con.print(f"corrupt: {info['corrupt']}")
    if info.get("corrupt_chunks"):
        con.print(f"corrupt chunks skipped: {info['corrupt_chunks']}")
    rows = [
        ("start (UTC)", info.get("start_time_utc")),
        ("duration", f"{_fmt(info.get('duration_s'), 3)} s"),
        ("experiment", info.get("experiment")),
        ("outcome", info.get("outcome")),
        ("software", info.get("software_version")),
        ("vehicle", ", ".join(f"{k}={v}" for k, v in (info.get("vehicle") or {}).items()) or None),
        ("setup", ", ".join(f"{k}={v}" for k, v in (info.get("setup") or {}).items()) or None),
        ("messages", info.get("messages")),
    ]
    for k, v in rows:
        con.print(f"{k:>12}: {_fmt(v)}")
    if info.get("phases"):
        con.print(f"{'phases':>12}: " + ", ".join(
            f"{p['phase']}@{_fmt(p['start_s'], 2)}s" for p in info["phases"]))
    loop = info.get("loop")
    if loop:
        con.print(f"{'loop':>12}: rate {_fmt(loop.get('rate_hz'))} Hz, deadline misses "
                  f"{_fmt(loop.get('deadline_miss_pct'))} %, latency p50 "
                  f"{_fmt(loop.get('latency_ms_p50'))} / p99 {_fmt(loop.get('latency_ms_p99'))} ms")
    link = info.get("link")
    if link:
        con.print(f"{'link':>12}: rx {link.get('rx_msgs')} tx {link.get('tx_msgs')} bad crc "
                  f"{link.get('rx_bad_crc')} dropped {link.get('rx_dropped')} out of order "
                  f"{link.get('rx_out_of_order')}")
    t = Table(title="channels", title_justify="left", show_edge=False, pad_edge=False)
    for col, just in (("topic", "left"), ("schema", "left"), ("messages", "right"),
                      ("rate [Hz]", "right"), ("first [s]", "right"), ("last [s]", "right")):
        t.add_column(col, justify=just)  # type: ignore[arg-type]
    for c in info["channels"]:
        t.add_row(c["topic"], c["schema"], str(c["messages"]), _fmt(c["rate_hz"], 1),
                  _fmt(c["first_s"], 3), _fmt(c["last_s"], 3))
    con.print(t)
    ev = info.get("safety_events") or []
    con.print(f"safety events: {len(ev)}")
    for e in ev:
        con.print(f"  {_fmt(e['time_s'], 3):>9} s  {e['kind']} -> {e['action']}: "
                  f"{e.get('message') or ''}")
    return buf.getvalue().rstrip() + "\n"


def list_logs(log_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """One entry per ``*.mcap`` in ``log_dir`` (sorted by name = by time); unreadable files
    get an ``error`` entry instead of stopping the listing. Cheap: no full decode."""
    d = Path(log_dir)
    if not d.exists():
        raise LogError(f"{d}: no such log directory")
    if not d.is_dir():
        raise LogError(f"{d}: not a directory")
    out = []
    for p in sorted(d.glob("*.mcap")):
        entry: dict[str, Any] = {"file": p.name, "size_bytes": p.stat().st_size}
        try:
            with open_log(p) as log:
                md = log.metadata
                summ = log.last_message(SUMMARY) if log.start_time_ns is not None else None
                s = summ.data if summ is not None and isinstance(summ.data, dict) else {}
                t0, t1 = log.start_time_ns, log.end_time_ns
                entry.update({
                    "start_time_utc": _start_utc(log),
                    "experiment": (md.get("experiment", {}).get("name") or s.get("experiment")
                                   or _experiment_from_name(p) or None),
                    "outcome": s.get("outcome") or ("truncated" if log.truncated else "unknown"),
                    "duration_s": _rel(t1, t0),
                    "truncated": log.truncated,
                })
        except AntxError as exc:
            entry["error"] = str(exc).removeprefix(f"{p}: ")
        out.append(entry)
    return out


def format_list(entries: list[dict[str, Any]]) -> str:
    lines = []
    for e in entries:
        size = f"{e['size_bytes'] / 1e6:7.2f} MB"
        if "error" in e:
            lines.append(f"{'-':<20}  {'-':<20}  {'error':<22}  {'-':>9}  {size}  {e['file']}"
                         f"  ({e['error']})")
            continue
        start = (e.get("start_time_utc") or "-").replace("T", " ")[:19]
        dur = "-" if e.get("duration_s") is None else f"{e['duration_s']:.1f} s"
        outcome = e["outcome"] + (" (truncated)" if e.get("truncated") and
                                  e["outcome"] != "truncated" else "")
        lines.append(f"{start:<20}  {(e.get('experiment') or '-'):<20}  {outcome:<22}  "
                     f"{dur:>9}  {size}  {e['file']}")
    return "\n".join(lines) + ("\n" if lines else "")


def info_json(info: Mapping[str, Any]) -> str:
    return json.dumps(info, indent=2, default=str)
