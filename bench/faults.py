"""The fault campaign: ``python -m bench.faults``.

Every fault of issue 14 (packet loss, delay, link drop, corruption, battery sag, gust, ground
station mode switch, SIGTERM and SIGKILL of the daemon), injected by the bundled emulator into a
real ``antx-offboard fly`` over UDP, on both emulator vehicles (antx with the ANT-X model,
sih_quadx with its own model), on doublet_u and on a long_sweep cut to 12 s. Each run is
checked against the documented reaction (bench/faults_cases.py) and the invariants
(bench/faults_check.py); the Markdown table goes to stdout, progress to stderr, and everything
to ``--out`` (default bench/faults_results.json, ignored by git).

    python -m bench.faults                       # the default campaign, about 8-10 min on 2 cores
    python -m bench.faults --quick               # one run per fault kind, antx, doublet_u
    python -m bench.faults --only drop,sigkill --vehicles antx --jobs 1

Exit code 0 when no invariant was violated, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

from .emulator import ROOT
from .faults_cases import EXPECTED, KINDS, Case, campaign
from .faults_check import RunResult, check_run
from .faults_run import run_case
from .procstats import log, machine

__all__ = ["SWEEP_CASES", "main", "markdown", "sweep_experiment"]

DEFAULT_OUT = ROOT / "bench" / "faults_results.json"
DOUBLET = "doublet_u"
SWEEP_NAME = "long_sweep_12s"
#: the faults also flown on the sweep (an output-stage excitation, the guard's x2.5 limits)
SWEEP_CASES = ("loss 20 %", "drop 2 s", "GCS mode switch POSCTL", "SIGTERM")


def sweep_experiment(directory: Path, duration_s: float = 12.0) -> Path:
    """configs/experiments/long_sweep.yaml cut to ``duration_s`` of sweep, written to ``directory``."""
    d = yaml.safe_load((ROOT / "configs" / "experiments" / "long_sweep.yaml").read_text())
    d["name"] = SWEEP_NAME
    d["description"] = f"long_sweep cut to {duration_s:g} s (fault campaign)"
    d["signal"]["duration_s"] = duration_s
    path = directory / f"{SWEEP_NAME}.yaml"
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def _one(case: Case, vehicle: str, experiment: str, exp_label: str, work: Path, keep: bool) -> RunResult:
    slug = f"{exp_label}_{case.name}_{vehicle}".replace(" ", "_").replace("/", "").replace("%", "pct")
    wd = work / slug
    t0 = time.monotonic()
    rec = run_case(case, vehicle, wd, experiment=experiment)
    res = check_run(rec)
    res.detail["experiment"] = exp_label
    if res.violations:
        res.detail["stderr_tail"] = rec.stderr.strip().splitlines()[-8:]
        res.detail["workdir"] = str(wd)
        g = rec.gcs     # what the ground station saw, for the post-mortem
        (wd / "gcs.json").write_text(json.dumps({"heartbeats": g.heartbeats, "texts": g.texts,
                                                 "samples": g.samples[::10], "onset_sim_s": rec.onset_sim_s,
                                                 "onset_ns": rec.onset_ns}))
    elif not keep:
        shutil.rmtree(wd, ignore_errors=True)
    mark = "ok" if not res.violations else f"{len(res.violations)} VIOLATION(S): " + "; ".join(res.violations)
    log(f"{exp_label} / {case.name} / {vehicle}: {res.outcome}, exit {res.vehicle_exit}, "
        f"reaction {res.reaction_s}, {time.monotonic() - t0:.1f} s: {mark}")
    return res


def markdown(results: list[RunResult], meta: dict[str, Any]) -> str:
    """The campaign's Markdown: machine and date, the table, then every violation."""
    rows: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        rows.setdefault((r.detail.get("experiment", DOUBLET), r.case), []).append(r)
    m = meta["machine"]
    lines = [(f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_gb']} GB, {m['os']}, "
              f"Python {m['python']}. Date: {meta['date']}. Command: `{meta['command']}` "
              f"({meta['wall_s']:.0f} s, {meta['jobs']} jobs)."), "",
             ("| experiment | fault | clock | runs | outcomes | vehicle left OFFBOARD by "
              "| worst reaction s | invariant violations |"),
             "|---|---|---|---|---|---|---|---|"]
    for (exp, name), rs in rows.items():
        outs = Counter(r.outcome for r in rs)
        exits = Counter(r.vehicle_exit for r in rs)
        reacts = [r.reaction_s for r in rs if r.reaction_s is not None]
        worst = f"{max(reacts):.3f}" if reacts else "n/a"
        nviol = sum(len(r.violations) for r in rs)
        veh = ", ".join(sorted({r.vehicle for r in rs}))
        lines.append(f"| {exp} | {name} | {rs[0].clock} | {len(rs)} ({veh}) | "
                     + ", ".join(f"{k} {v}" for k, v in sorted(outs.items())) + " | "
                     + ", ".join(f"{k} {v}" for k, v in sorted(exits.items())) + f" | {worst} | "
                     + (f"**{nviol}**" if nviol else "0") + " |")
    total = sum(len(r.violations) for r in results)
    lines += ["", f"{len(results)} runs, {total} invariant violations."]
    bad = [r for r in results if r.violations]
    if bad:
        lines += ["", "Violations:", ""]
        for r in bad:
            for v in r.violations:
                lines.append(f"- {r.detail.get('experiment', DOUBLET)} / {r.case} / {r.vehicle}: {v}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.faults", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="one run per fault kind, first vehicle, doublet_u only")
    p.add_argument("--vehicles", default="antx,sih_quadx", help="comma-separated emulator vehicles")
    p.add_argument("--only", default="", help=f"comma-separated fault kinds ({', '.join(KINDS)})")
    p.add_argument("--jobs", type=int, default=2, help="runs in parallel (default 2)")
    p.add_argument("--no-sweep", action="store_true", help="skip the cut-short long_sweep runs")
    p.add_argument("--keep", action="store_true", help="keep every run's logs (default: only violating runs')")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results JSON (default bench/faults_results.json)")
    a = p.parse_args(argv)
    vehicles = tuple(v.strip() for v in a.vehicles.split(",") if v.strip())
    for v in vehicles:
        if v not in ("antx", "sih_quadx"):
            p.error(f"--vehicles: unknown vehicle {v!r} (antx, sih_quadx)")
    only = tuple(k.strip() for k in a.only.split(",") if k.strip())
    if a.jobs < 1:
        p.error("--jobs must be >= 1")
    try:
        runs = [(c, v, DOUBLET, DOUBLET) for c, v in campaign(vehicles, only, a.quick)]
    except ValueError as exc:
        p.error(str(exc))
    work = Path(tempfile.mkdtemp(prefix="antx-faults-"))
    if not a.quick and not a.no_sweep:
        sweep = str(sweep_experiment(work))
        runs += [(c, v, sweep, SWEEP_NAME) for c, v in campaign(vehicles, only) if c.name in SWEEP_CASES]
    # real-time runs first (the long ones), so the lockstep ones fill the gaps at the end; the
    # table keeps the campaign's order
    todo = sorted(range(len(runs)), key=lambda i: runs[i][0].clock != "realtime")
    meta = {"machine": machine(), "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "command": "python -m bench.faults " + " ".join(sys.argv[1:] if argv is None else argv),
            "jobs": a.jobs}
    log(f"{len(runs)} runs, {a.jobs} at a time; work directory {work}")
    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=a.jobs) as ex:
        done = dict(zip(todo, ex.map(lambda i: _one(*runs[i], work, a.keep), todo)))
    results = [done[i] for i in range(len(runs))]
    meta["wall_s"] = time.monotonic() - t0
    text = markdown(results, meta)
    print(text)
    violations = sum(len(r.violations) for r in results)
    doc = {**meta, "violations": violations, "runs": [r.as_dict() for r in results],
           "expected": {k: {"outcomes": sorted(e.outcomes), "events": e.events, "exit_vehicle": e.exit_vehicle,
                            "land": e.land, "reaction_bound_s": e.reaction_bound_s, "why": e.why}
                        for k, e in EXPECTED.items()},
           "markdown": text}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(doc, indent=1, default=str))
    log(f"wrote {a.out}; {violations} invariant violations in {len(results)} runs, {meta['wall_s']:.0f} s")
    if not any(r.violations for r in results) and not a.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if violations else 0


if __name__ == "__main__":
    sys.exit(main())
