"""``antx-offboard experiments``: list the experiment catalogue (or check given files)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "experiments",
        help="list the experiment catalogue (name, axis, signal, duration, band)",
        description=(
            "List the identification and tracking experiments of configs/experiments/ "
            "(set ANTX_CONFIG_DIR to use another config directory). With NAME or PATH "
            "arguments, load and show only those: a quick check of an experiment file."
        ),
    )
    p.add_argument("names", nargs="*", metavar="NAME|PATH",
                   help="catalogue names or experiment YAML paths (default: the whole catalogue)")
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    p.set_defaults(func=_run)


def _fmt_amplitude(e: Any) -> str:
    a, u = e.amplitude, e.units
    if e.channel == "yaw_angle":
        import math

        return f"{math.degrees(a['rates']):g} deg"
    if a["rates"] == a["torque"] and u["rates"] == u["torque"]:
        return f"{a['rates']:g} {u['rates']}"
    return f"rates {a['rates']:g} {u['rates']}, torque {a['torque']:g}"


def _rows(experiments: list[Any]) -> list[tuple[str, ...]]:
    rows = [("NAME", "AXIS", "CHANNEL", "INJECTION", "SIGNAL", "DURATION", "BAND", "AMPLITUDE")]
    for e in experiments:
        lo, hi = e.band_hz
        rows.append((
            e.name, e.axis, e.channel, e.injection, e.signal.type,
            f"{e.total_s:g} s ({e.settle_s:g}+{e.excite_s:g}+{e.recover_s:g})",
            f"{lo:.3g}-{hi:.3g} Hz", _fmt_amplitude(e),
        ))
    return rows


def _run(args: argparse.Namespace) -> int:
    from ..files import catalogue, load_experiment

    exps = [load_experiment(n) for n in args.names] if args.names else catalogue()
    out = sys.stdout
    if args.json:
        json.dump([e.to_dict() for e in exps], out, indent=2)
        out.write("\n")
        return 0
    if not exps:
        from ..paths import experiments_dir

        print(f"no experiments in {experiments_dir()}", file=out)
        return 0
    rows = _rows(exps)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        out.write("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() + "\n")
    return 0
