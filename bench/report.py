"""The report: verdicts against the targets, ratios to MAVSDK, and the Markdown table.

Everything here reads the results dict ``run.py`` builds (after :func:`clean`); nothing measures.
"""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["clean", "fmt", "ratios", "sustained", "table", "verdicts"]


def clean(obj: Any) -> Any:
    """JSON-safe: NaN/inf -> None, rounded floats."""
    if isinstance(obj, float):
        return None if not math.isfinite(obj) else round(obj, 4)
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    return obj


def sustained(rows: list[dict]) -> float:
    """Highest target rate met: achieved >= 99 % of the target with < 1 % deadline misses."""
    best = 0.0
    for r in rows:
        a, m = r.get("achieved_hz"), r.get("deadline_miss_pct")
        if a is not None and m is not None and a >= 0.99 * r["target_hz"] and m < 1.0:
            best = max(best, r["target_hz"])
    return best


def ratios(ours: list[dict], other: list[dict]) -> dict:
    """Ours / theirs per target rate (achieved rate, p99 latency) and the sustained rates."""
    per_rate = []
    by = {r["target_hz"]: r for r in other}
    for r in ours:
        o = by.get(r["target_hz"])
        if o is None:
            continue
        a1, a2 = r.get("achieved_hz"), o.get("achieved_hz")
        l1, l2 = r.get("latency_ms_p99"), o.get("latency_ms_p99")
        per_rate.append({"target_hz": r["target_hz"],
                         "achieved_hz": a1 / a2 if a1 and a2 else None,
                         "latency_p99": l1 / l2 if l1 and l2 else None})
    s1, s2 = sustained(ours), sustained(other)
    return {"per_rate": per_rate, "sustained_hz": {"ours": s1, "theirs": s2},
            "sustained_rate": (s1 / s2) if s2 else None}


def fmt(v: Any, nd: int = 1, unit: str = "") -> str:
    """``v`` with ``nd`` decimals (floats) and ``unit``; "-" for None and non-finite values."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}{unit}"
    return f"{v}{unit}"


def verdicts(res: dict) -> list[tuple[str, str, str]]:
    """(target, measured, PASS/MISS) for the project's performance targets."""
    out = []
    cl = {r["target_hz"]: r for r in res.get("closed_loop", [])}
    r250 = cl.get(250.0)
    if r250:
        p99 = r250.get("latency_ms_p99")
        out.append(("p99 latency < 2 ms at 250 Hz", f"{fmt(p99, 3)} ms",
                    "PASS" if p99 is not None and p99 < 2.0 else "MISS"))
    s = sustained(res.get("closed_loop", []))
    if res.get("closed_loop"):
        out.append((">= 500 Hz sustained with < 1 % misses", f"{s:g} Hz", "PASS" if s >= 500 else "MISS"))
    for key, label in (("mavsdk", "MAVSDK native"), ("mavsdk_grpc", "MAVSDK gRPC")):
        rt = res.get("ratios", {}).get(key)
        if not rt or not res.get(key):
            continue
        s_us, s_them = rt["sustained_hz"]["ours"], rt["sustained_hz"]["theirs"]
        ratio = rt.get("sustained_rate")
        txt = f"sustained {s_us:g} vs {s_them:g} Hz" + (f" ({ratio:.1f}x)" if ratio else "")
        lat = [x.get("latency_p99") for x in rt["per_rate"] if x["target_hz"] <= s_them]
        lat_ok = bool(lat) and all(v is not None and v < 1.0 for v in lat)
        if s_them:
            txt += f"; p99 latency ours/theirs {max(v or math.inf for v in lat):.2f} at rates {label} keeps up with"
        else:
            allr = [x.get("latency_p99") for x in rt["per_rate"] if x.get("latency_p99") is not None]
            if allr:
                txt += f"; neither sustains a rate here; p99 latency ours/theirs {min(allr):.2f}..{max(allr):.2f}"
        ok = (ratio is not None and ratio >= 5.0) or lat_ok
        out.append((f">= 5x {label} sustained rate, or lower p99 latency where it keeps up", txt, "PASS" if ok else "MISS"))
    cs = res.get("controller_step_us", {})
    p99s = [v.get("p99") for v in (cs.get("per_stage") or {}).values()] if cs.get("per_stage") else [cs.get("p99")]
    p99s = [x for x in p99s if x is not None]
    if p99s:
        out.append(("control tick (controller + safety + sequencer) p99 < 100 us, worst stage", f"{max(p99s):.1f} us", "PASS" if max(p99s) < 100 else "MISS"))
    return out


def _not_run(label: str, row: dict, failed_label: str | None = None) -> str | None:
    """The table line of a row that was skipped (``note``) or failed (``error``), else None."""
    if row.get("note"):
        return f"| {label} | {row['note']} |"
    if row.get("error"):
        return f"| {failed_label or label} | failed: {row['error']} |"
    return None


def _scalars(name: str, row: dict) -> list[str]:
    """One table line per number of a module's row, and its note or error."""
    out = []
    for k, v in row.items():
        if isinstance(v, (int, float)):
            out.append(f"| {name} {k} | {fmt(float(v), 2)} |")
        elif k in ("note", "error"):
            out.append(f"| {name} | {v} |")
    return out


def table(res: dict) -> str:
    """The Markdown table printed at the end of ``python -m bench`` (from the cleaned results)."""
    m = res["machine"]
    L = [f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_gb']} GB, {m['os']}, Python {m['python']}. "
         f"Date: {res['date']}. Command: `{res['command']}`.", ""]
    L += ["| target | measured | verdict |", "|---|---|---|"]
    for t, v, ok in verdicts(res):
        L.append(f"| {t} | {v} | **{ok}** |")
    L += ["", "Closed loop, real time over UDP, measured at the emulator's port (same for every client):", "",
          "| client | target Hz | achieved Hz | misses % | latency p50 ms | latency p99 ms | unanswered % "
          "| jitter p99 ms | telemetry Hz | CPU % | other load % |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, name in (("closed_loop", "antx (ours)"), ("mavsdk", "MAVSDK native 4.x"), ("mavsdk_grpc", "MAVSDK gRPC")):
        rows = res.get(key)
        if isinstance(rows, dict) and rows.get("error"):
            L.append(f"| {name} | - | {rows['error']} | | | | | | | |")
            continue
        for r in rows or []:
            if r.get("error"):
                L.append(f"| {name} | {r['target_hz']:g} | failed: {r['error'][:80]} | | | | | | | |")
                continue
            L.append(f"| {name} | {r['target_hz']:g} | {fmt(r.get('achieved_hz'))} | {fmt(r.get('deadline_miss_pct'), 2)} "
                     f"| {fmt(r.get('latency_ms_p50'), 3)} | {fmt(r.get('latency_ms_p99'), 3)} | {fmt(r.get('unanswered_pct'), 1)} "
                     f"| {fmt(r.get('period_jitter_ms_p99'), 3)} | {fmt(r.get('telemetry_hz'))} | {fmt(r.get('cpu_pct'))} | {fmt(r.get('background_cpu_pct'))} |")
    rt = res.get("ratios", {})
    if rt:
        L += ["", "| ratio ours / MAVSDK | " + " | ".join(f"{x['target_hz']:g} Hz" for x in
                                                          (rt.get('mavsdk') or rt.get('mavsdk_grpc') or {}).get('per_rate', [])) + " | sustained |"]
        n = len((rt.get('mavsdk') or rt.get('mavsdk_grpc') or {}).get('per_rate', []))
        L.append("|---" * (n + 2) + "|")
        for key, name in (("mavsdk", "native"), ("mavsdk_grpc", "gRPC")):
            r = rt.get(key)
            if not r:
                continue
            L.append(f"| achieved rate vs {name} | " + " | ".join(fmt(x['achieved_hz'], 2) for x in r['per_rate'])
                     + f" | {r['sustained_hz']['ours']:g} / {r['sustained_hz']['theirs']:g} Hz |")
            L.append(f"| p99 latency vs {name} | " + " | ".join(fmt(x['latency_p99'], 2) for x in r['per_rate']) + " | |")
    L += ["", "| other rows | value |", "|---|---|"]
    cs = res.get("controller_step_us", {})
    if isinstance(cs.get("per_stage"), dict):
        for st, v in cs["per_stage"].items():
            L.append(f"| control tick (safety + sequencer + controller), {st} stage | p50 {fmt(v.get('p50'))} us, "
                     f"p99 {fmt(v.get('p99'))} us wall, p99 {fmt(v.get('cpu_p99'))} us on the thread CPU clock "
                     f"(controller step alone: p50 {fmt(v.get('controller_only_p50'))}, "
                     f"p99 {fmt(v.get('controller_only_p99'))} us) |")
    elif cs.get("p50") is not None:
        L.append(f"| controller step | p50 {fmt(cs.get('p50'))} us, p99 {fmt(cs.get('p99'))} us |")
    else:
        L.append(f"| controller step | {cs.get('note') or cs.get('error', '-')} |")
    for k, v in (res.get("safety") or {}).items():
        if isinstance(v, float):
            L.append(f"| safety {k} | {v:.2f} |")
    for key in ("bench_ident", "bench_analyze", "bench_campaign"):
        row = res.get(key)
        if isinstance(row, dict) and row:
            L.append(f"| {key[6:]} | " + json.dumps(clean(row), separators=(", ", ": "))[:600] + " |")
    rt = res.get("realtime") or {}
    for row in rt.get("fly") or []:
        L.append(f"| real-time deadlines, fly doublet_w at {row['target_hz']} Hz (< 1 % misses, rate within 3 %) | "
                 f"{fmt(row.get('rate_hz'))} Hz, {fmt(row.get('deadline_miss_pct'), 2)} % misses: **{row['verdict']}** |")
    if isinstance(rt.get("emulator_clock"), dict):
        ec = rt["emulator_clock"]
        L.append(f"| emulator in real time: simulated s per wall s (1 +- 0.3) | {fmt(ec.get('sim_per_wall'), 3)}: "
                 f"**{ec.get('verdict')}** |")
    em = res.get("emulator") or {}
    for c in em.get("cases") or []:
        if isinstance(c, dict) and c.get("rtf") is not None:
            L.append(f"| emulator real-time factor in lockstep, physics {c.get('rate_hz', 0):g} Hz, controller "
                     f"{c.get('ctrl_hz', 0):g} Hz | x{fmt(c['rtf'])} ({fmt(c.get('sim_s'))} s simulated in {fmt(c.get('wall_s'), 2)} s) |")
    L += _scalars("emulator", em)
    ls = res.get("long_sweep_lockstep") or {}
    if ls:
        if (line := _not_run("long_sweep in lockstep", ls)) is not None:
            L.append(line)
        else:
            L.append(f"| long_sweep in lockstep: wall time | {fmt(ls.get('wall_s'))} s for {fmt(ls.get('flight_s'))} s "
                     f"flown (x{fmt(ls.get('realtime_factor'))}), outcome {ls.get('outcome')}, log {fmt(ls.get('log_mb'), 2)} MB |")
            for kind in ("csv", "mat"):
                if ls.get(f"export_{kind}_s") is not None:
                    L.append(f"| `log export --format {kind}` of that log | {fmt(ls[f'export_{kind}_s'], 2)} s |")
                elif ls.get(f"export_{kind}_error"):
                    L.append(f"| `log export --format {kind}` | failed: {ls[f'export_{kind}_error']} |")
    L += _scalars("flight log", res.get("flightlog") or {})
    for k, v in (res.get("post_flight") or {}).items():
        if not isinstance(v, dict):
            L.append(f"| post-flight | {v} |")
            continue
        L.append(f"| {k} | " + (f"{fmt(v.get('wall_s'), 2)} s" if v.get("wall_s") is not None else v.get("note", v.get("error", "-"))) + " |")
    sc = res.get("scaling") or {}
    if sc.get("loop_cpu"):
        L.append("| loop CPU vs rate (ours, % of one core; us per tick) | " + ", ".join(
            f"{x['target_hz']:g} Hz: {fmt(x['cpu_pct'])} % ({fmt(x['cpu_us_per_tick'], 0)} us)" for x in sc["loop_cpu"]) + " |")
    lf = sc.get("long_flight") or {}
    if lf:
        if (line := _not_run("memory over a long real-time flight", lf,
                             f"memory, {lf.get('duration_s', 0):g} s real-time flight")) is not None:
            L.append(line)
        else:
            L.append(f"| memory, {lf['duration_s']:g} s real-time flight at {lf['rate_hz']:g} Hz | RSS {fmt(lf.get('rss_mb_start'))} MB"
                     f" -> {fmt(lf.get('rss_mb_end'))} MB (growth {fmt(lf.get('rss_growth_mb'), 1)} MB), CPU {fmt(lf.get('cpu_pct'))} %,"
                     f" log {fmt(lf.get('log_mb_per_min'), 2)} MB/min, outcome {lf.get('outcome')} |")
    for note in res.get("notes", []):
        L.append(f"\n{note}")
    return "\n".join(L)
