"""The report: the headline rows (targets, each against its baseline of the same run), ratios to
MAVSDK and to the pymavlink floor, and the Markdown table.

Everything here reads the results dict ``run.py`` builds (after :func:`clean`); nothing measures.
"""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["all_of", "clean", "fmt", "headline", "ratio", "ratios", "sustained", "table", "verdict"]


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
    """Ours / theirs per target rate (achieved rate, p50 and p99 latency, CPU) and the sustained
    rates (rows that failed are left out)."""
    per_rate = []
    by = {r["target_hz"]: r for r in other if isinstance(r, dict) and not r.get("error")}
    for r in ours:
        if not isinstance(r, dict) or r.get("error"):
            continue
        o = by.get(r["target_hz"])
        if o is None:
            continue
        a1, a2 = r.get("achieved_hz"), o.get("achieved_hz")
        per_rate.append({"target_hz": r["target_hz"],
                         "achieved_hz": ratio(a1, a2) if a1 else None,
                         "latency_p50": ratio(r.get("latency_ms_p50"), o.get("latency_ms_p50")),
                         "latency_p99": ratio(r.get("latency_ms_p99"), o.get("latency_ms_p99")),
                         "cpu": ratio(r.get("cpu_pct"), o.get("cpu_pct"))})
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


def ratio(a: Any, b: Any) -> float | None:
    """a / b, or None when either is missing or not finite, or b is 0."""
    if not isinstance(a, (int, float)) or not isinstance(b, (int, float)):
        return None
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return a / b


def verdict(value: Any, op: str, limit: float) -> str:
    """"PASS" when ``value op limit`` holds (op one of <, <=, >, >=), "MISS" when it does not,
    "-" when there is no value."""
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        return "-"
    ok = {"<": value < limit, "<=": value <= limit, ">": value > limit, ">=": value >= limit}[op]
    return "PASS" if ok else "MISS"


def all_of(*vs: str) -> str:
    """The verdict of several conditions: MISS if any misses, "-" if any is unmeasured."""
    if "MISS" in vs:
        return "MISS"
    return "-" if "-" in vs else "PASS"


def _row_at(rows: Any, hz: float) -> dict:
    if not isinstance(rows, list):
        return {}
    for r in rows:
        if isinstance(r, dict) and r.get("target_hz") == hz and not r.get("error"):
            return r
    return {}


def _x(v: float | None, of: str) -> str:
    return "-" if v is None else f"{v:.2f}x {of}"


def _load(*rows: dict) -> str:
    vals = [fmt(r.get("background_cpu_pct"), 0) for r in rows if r]
    return " / ".join(vals) if vals else "-"


def headline(res: dict) -> list[dict]:
    """The issue-15 targets, each measured against its baseline of the same run.

    One dict per row: ``figure``, ``target``, ``measured``, ``baseline``, ``ratio`` (text:
    "0.45x MAVSDK", "1.8x floor", or measured / target where there is no baseline to run),
    ``verdict`` (PASS / MISS / "-" when not measured), ``load`` (other load % of one core of
    the runs, ours / baseline's; the 1-min load average for the in-process rows) and
    ``value`` / ``baseline_value`` / ``ratio_value`` (the numbers).
    """
    out: list[dict] = []

    def add(figure, target, measured, baseline, ratio_txt, ok, load="-", value=None, base=None, rv=None):
        out.append({"figure": figure, "target": target, "measured": measured, "baseline": baseline,
                    "ratio": ratio_txt, "verdict": ok, "load": load, "value": value,
                    "baseline_value": base, "ratio_value": rv})

    ours, floor, nat = (_row_at(res.get(k), 250.0) for k in ("closed_loop", "floor", "mavsdk"))
    cpu, cpu_nat, cpu_fl = ours.get("cpu_pct"), nat.get("cpu_pct"), floor.get("cpu_pct")

    def cpu_txt(r: dict) -> str:
        return (f"{fmt(r.get('cpu_pct'))} % ({fmt(r.get('cpu_ms_per_tick'), 3)} ms/tick)"
                if r.get("cpu_pct") is not None else "-")

    r_nat = ratio(cpu, cpu_nat)
    add("CPU at 250 Hz, daemon + log writer", "<= 10 % of a core (<= 0.4 ms/tick)", cpu_txt(ours),
        "MAVSDK native " + cpu_txt(nat), _x(r_nat, "MAVSDK"), verdict(cpu, "<=", 10.0),
        _load(ours, nat), cpu, cpu_nat, r_nat)
    add("CPU at 250 Hz vs MAVSDK native, same run", "<= 0.5x", cpu_txt(ours), "MAVSDK native " + cpu_txt(nat),
        _x(r_nat, "MAVSDK"), verdict(r_nat, "<=", 0.5), _load(ours, nat), cpu, cpu_nat, r_nat)
    r_fl = ratio(cpu, cpu_fl)
    add("CPU at 250 Hz vs the pymavlink floor (no target)", "-", cpu_txt(ours), "floor " + cpu_txt(floor),
        _x(r_fl, "floor"), "-", _load(ours, floor), cpu, cpu_fl, r_fl)
    p50, p50_fl = ours.get("latency_ms_p50"), floor.get("latency_ms_p50")
    r50 = ratio(p50, p50_fl)
    add("latency p50 at 250 Hz vs the pymavlink floor", "<= 2x floor", f"{fmt(p50, 3)} ms", f"floor {fmt(p50_fl, 3)} ms",
        _x(r50, "floor"), verdict(r50, "<=", 2.0), _load(ours, floor), p50, p50_fl, r50)
    p99, p99_fl = ours.get("latency_ms_p99"), floor.get("latency_ms_p99")
    r99 = ratio(p99, p99_fl)
    add("latency p99 at 250 Hz", "<= 0.5 ms", f"{fmt(p99, 3)} ms", f"floor {fmt(p99_fl, 3)} ms",
        _x(r99, "floor"), verdict(p99, "<=", 0.5), _load(ours, floor), p99, p99_fl, r99)
    o5, f5 = _row_at(res.get("closed_loop"), 500.0), _row_at(res.get("floor"), 500.0)
    m5, m5_fl = o5.get("deadline_miss_pct"), f5.get("deadline_miss_pct")
    r5 = ratio(m5, m5_fl)
    add("500 Hz real time: deadline misses", "< 1 %", f"{fmt(m5, 2)} % (achieved {fmt(o5.get('achieved_hz'))} Hz)",
        f"floor {fmt(m5_fl, 2)} %", _x(r5, "floor"), verdict(m5, "<", 1.0), _load(o5, f5), m5, m5_fl, r5)
    ls = _row_at(res.get("lockstep"), 1000.0)
    keep = ls.get("keep_up")
    add("1000 Hz in lockstep: the loop keeps up (vehicle time)", ">= 0.99 of 1000 Hz",
        f"{fmt(ls.get('achieved_hz'))} Hz, {fmt(ls.get('unanswered_pct'), 1)} % unanswered, "
        f"x{fmt(ls.get('realtime_factor'), 2)} real time, {fmt(ls.get('cpu_ms_per_tick'), 3)} ms CPU/tick",
        "1000 Hz (target)", _x(keep, "target"), verdict(keep, ">=", 0.99), _load(ls), ls.get("achieved_hz"), 1000.0, keep)
    cs = res.get("controller_step_us") or {}
    rates = (cs.get("per_stage") or {}).get("rates") or {}
    la = f"avg {fmt(cs.get('load_avg_1min'), 2)}" if cs.get("load_avg_1min") is not None else "-"
    tick, step = rates.get("p99", cs.get("p99")), rates.get("controller_only_p99")
    r_ts = ratio(tick, step)
    add("control tick p99 (safety + sequencer + controller), rates stage", "< 40 us",
        f"{fmt(tick)} us wall (thread CPU clock {fmt(rates.get('cpu_p99'))} us)", f"Controller.step alone {fmt(step)} us",
        _x(r_ts, "step"), verdict(tick, "<", 40.0), la, tick, step, r_ts)
    add("Controller.step p99, rates stage", "< 25 us", f"{fmt(step)} us wall", "-",
        _x(ratio(step, 25.0), "target"), verdict(step, "<", 25.0), la, step, None, ratio(step, 25.0))
    lsw = res.get("long_sweep_lockstep") or {}
    wall, rtf, flown = lsw.get("wall_s"), lsw.get("realtime_factor"), lsw.get("flight_s")
    add("fly --experiment long_sweep --lockstep, end to end", "<= 7 s wall, >= x15",
        f"{fmt(wall)} s wall" + (f" ({lsw['outcome']})" if lsw.get("outcome") else ""),
        f"{fmt(flown)} s flown (real time)", f"x{fmt(rtf)} real time" if rtf is not None else "-",
        all_of(verdict(wall, "<=", 7.0), verdict(rtf, ">=", 15.0)), _load(lsw), wall, flown, rtf)
    emu = next((c for c in (res.get("emulator") or {}).get("cases") or []
                if isinstance(c, dict) and c.get("rate_hz") == 250.0 and c.get("ctrl_hz") == 250.0), {})
    rtf_e = emu.get("rtf")
    add("emulator alone, lockstep, physics 250 Hz / control 250 Hz", ">= x40",
        f"x{fmt(rtf_e)} ({fmt(emu.get('sim_s'))} s in {fmt(emu.get('wall_s'), 2)} s)" if rtf_e is not None else "-",
        "real time", f"x{fmt(rtf_e)} real time" if rtf_e is not None else "-", verdict(rtf_e, ">=", 40.0),
        f"avg {fmt(emu.get('load_avg_1min'), 2)}" if emu.get("load_avg_1min") is not None else "-",
        rtf_e, 1.0, rtf_e)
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


CLIENTS = (("closed_loop", "antx (ours)"), ("floor", "pymavlink floor"), ("mavsdk", "MAVSDK native 4.x"),
           ("mavsdk_grpc", "MAVSDK gRPC"))


def table(res: dict) -> str:
    """The Markdown table printed at the end of ``python -m bench`` (from the cleaned results)."""
    m = res["machine"]
    L = [(f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_gb']} GB, {m['os']}, Python {m['python']}. "
         f"Date: {res['date']}. Command: `{res['command']}`."), ""]
    L += [("Headline (issue 15): each figure against its baseline flown in the same run; ratio = measured / "
          "baseline (or / target where nothing else is run); other load % = CPU of the rest of the machine "
          "during the run, % of one core (ours / baseline's)."), "",
          "| figure | target | measured | baseline | ratio | verdict | other load % |",
          "|---|---|---|---|---|---|---|"]
    for h in res.get("headline") or headline(res):
        L.append(f"| {h['figure']} | {h['target']} | {h['measured']} | {h['baseline']} | {h['ratio']} "
                 f"| **{h['verdict']}** | {h['load']} |")
    loads = sorted(r["background_cpu_pct"] for k, _ in CLIENTS for r in (res.get(k) or [])
                   if isinstance(r, dict) and isinstance(r.get("background_cpu_pct"), (int, float)))
    if loads and loads[len(loads) // 2] > 25.0:
        L += ["", (f"Note: the rest of the machine used {loads[len(loads) // 2]:.0f} % of a core (median over "
                   "the real-time runs; quiet < 25 %): the real-time figures of this run are those of a "
                   "loaded machine.")]
    L += ["", ("Closed loop, real time over UDP, measured at the emulator's port (same for every client); "
          "x floor / x native: this row's p50 latency over the pymavlink floor's and its CPU over MAVSDK "
          "native's at the same rate:"), "",
          ("| client | target Hz | achieved Hz | misses % | latency p50 ms | p50 x floor | latency p99 ms "
          "| unanswered % | jitter p99 ms | telemetry Hz | CPU % | CPU x native | ms CPU/tick | other load % |"),
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    blank = " |" * 12
    for key, name in CLIENTS:
        rows = res.get(key)
        if isinstance(rows, dict) and (rows.get("error") or rows.get("note")):
            L.append(f"| {name} | - | {rows.get('error') or rows.get('note')} |" + blank[:-2])
            continue
        for r in rows or []:
            if r.get("error"):
                L.append(f"| {name} | {r['target_hz']:g} | failed: {r['error'][:80]} |" + blank[:-2])
                continue
            fl, nat = _row_at(res.get("floor"), r["target_hz"]), _row_at(res.get("mavsdk"), r["target_hz"])
            L.append(f"| {name} | {r['target_hz']:g} | {fmt(r.get('achieved_hz'))} | {fmt(r.get('deadline_miss_pct'), 2)} "
                     f"| {fmt(r.get('latency_ms_p50'), 3)} | {fmt(ratio(r.get('latency_ms_p50'), fl.get('latency_ms_p50')), 2)} "
                     f"| {fmt(r.get('latency_ms_p99'), 3)} | {fmt(r.get('unanswered_pct'), 1)} "
                     f"| {fmt(r.get('period_jitter_ms_p99'), 3)} | {fmt(r.get('telemetry_hz'))} | {fmt(r.get('cpu_pct'))} "
                     f"| {fmt(ratio(r.get('cpu_pct'), nat.get('cpu_pct')), 2)} | {fmt(r.get('cpu_ms_per_tick'), 3)} "
                     f"| {fmt(r.get('background_cpu_pct'))} |")
    lock = res.get("lockstep")
    if isinstance(lock, list) and lock:
        L += ["", "Closed loop in lockstep (the emulator waits for each answer; rates in vehicle time):", "",
              ("| client | target Hz | achieved Hz | keeps up (achieved / target) | unanswered % | x real time "
              "| CPU % | ms CPU/tick | emulator lockstep time-outs |"), "|---|---|---|---|---|---|---|---|---|"]
        for r in lock:
            if r.get("error"):
                L.append(f"| antx (ours) | {r['target_hz']:g} | failed: {r['error'][:80]} | | | | | | |")
                continue
            L.append(f"| antx (ours) | {r['target_hz']:g} | {fmt(r.get('achieved_hz'))} | {fmt(r.get('keep_up'), 3)} "
                     f"| {fmt(r.get('unanswered_pct'), 1)} | {fmt(r.get('realtime_factor'), 2)} | {fmt(r.get('cpu_pct'))} "
                     f"| {fmt(r.get('cpu_ms_per_tick'), 3)} | {fmt((r.get('emulator') or {}).get('lockstep_timeouts'))} |")
    rt = {k: v for k, v in (res.get("ratios") or {}).items() if v}
    if rt:
        cols = sorted({x["target_hz"] for r in rt.values() for x in r.get("per_rate", [])})
        L += ["", "| ratio ours / baseline | " + " | ".join(f"{hz:g} Hz" for hz in cols) + " | sustained |",
              "|---" * (len(cols) + 2) + "|"]
        for key, name in (("floor", "pymavlink floor"), ("mavsdk", "MAVSDK native"), ("mavsdk_grpc", "MAVSDK gRPC")):
            r = rt.get(key)
            if not r:
                continue
            by = {x["target_hz"]: x for x in r["per_rate"]}
            for what, label in (("achieved_hz", "achieved rate"), ("latency_p50", "p50 latency"),
                                ("latency_p99", "p99 latency"), ("cpu", "CPU")):
                sus = f" {r['sustained_hz']['ours']:g} / {r['sustained_hz']['theirs']:g} Hz |" if what == "achieved_hz" else " |"
                L.append(f"| {label} vs {name} | " + " | ".join(fmt((by.get(hz) or {}).get(what), 2) for hz in cols)
                         + f" |{sus}")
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
