"""``antx-offboard log info | export | plot | list``: post-flight tools on MCAP flight logs."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from ..errors import UsageError

__all__ = ["register"]


def _hz(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a positive rate in Hz, got {text}")
    return v


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "log", help="inspect, export and plot flight logs (MCAP)",
        description="Post-flight tools on the MCAP flight logs written by `fly`.")
    sub = p.add_subparsers(dest="log_command", metavar="ACTION", parser_class=type(p))
    p.set_defaults(func=lambda args: _usage(p))

    pi = sub.add_parser("info", help="flight summary: time, experiment, outcome, channels, events",
                        description="Summary of one flight log; works on a truncated file.")
    pi.add_argument("file", metavar="FILE", help="flight log (.mcap)")
    pi.add_argument("--json", action="store_true", help="print JSON instead of text")
    pi.set_defaults(func=_info)

    pe = sub.add_parser(
        "export", help="export to CSV (one file per channel) or MATLAB .mat",
        description="Export a flight log. csv: <out>/<channel>.csv with time_s (s from flight "
                    "start), log_time_ns, publish_time_ns and flattened fields. mat: "
                    "<out>/<flight>.mat with a struct per channel and ident.<axis> "
                    "identification arrays. Raw MAVLink channels only when named in --topics.")
    pe.add_argument("file", metavar="FILE", help="flight log (.mcap)")
    pe.add_argument("--format", required=True, choices=("csv", "mat"), dest="fmt")
    pe.add_argument("--out", metavar="DIR", help="output directory (default: next to the log, "
                                                 "a folder named like it)")
    pe.add_argument("--topics", nargs="+", metavar="TOPIC",
                    help="only these channels (topic or channel name: /vehicle/attitude or "
                         "attitude)")
    pe.add_argument("--resample", type=_hz, metavar="HZ",
                    help="uniformly resample periodic channels at HZ")
    pe.set_defaults(func=_export)

    pp = sub.add_parser("plot", help="PNG figures per axis, frequency content, overview",
                        description="Plot a flight: per axis command vs filtered vs measured, "
                                    "excitation, control input, phases, safety events.")
    pp.add_argument("file", metavar="FILE", help="flight log (.mcap)")
    pp.add_argument("--out", metavar="DIR", help="output directory (default: next to the log, "
                                                 "a folder named like it)")
    pp.set_defaults(func=_plot)

    pl = sub.add_parser("list", help="flights in a log directory, one line each",
                        description="One line per flight: start time, experiment, outcome, "
                                    "duration, size, file.")
    pl.add_argument("dir", metavar="DIR", nargs="?",
                    help="log directory (default: log.dir of the config)")
    pl.add_argument("--config", metavar="PATH", help="config file for the default directory")
    pl.add_argument("--json", action="store_true", help="print JSON")
    pl.set_defaults(func=_list)


def _usage(p: argparse.ArgumentParser) -> int:
    p.print_help(sys.stderr)
    return 2


def _info(args: argparse.Namespace) -> int:
    from ..flightlog.info import format_info, info_json, log_info

    info = log_info(args.file)
    sys.stdout.write(info_json(info) + "\n" if args.json else format_info(info))
    return 0


def _export(args: argparse.Namespace) -> int:
    from ..flightlog.export import export_log

    res = export_log(args.file, args.fmt, args.out, args.topics, args.resample)
    for f in res.files:
        print(f)
    if res.truncated:
        print("note: the log is truncated; exported the data it holds", file=sys.stderr)
    return 0


def _plot(args: argparse.Namespace) -> int:
    from ..flightlog.plot import plot_log

    res = plot_log(args.file, args.out)
    for f in res.files:
        print(f)
    return 0


def _list(args: argparse.Namespace) -> int:
    from ..flightlog.info import format_list, list_logs

    d = args.dir
    if d is None:
        from ..files import load_config

        d = load_config(args.config).log.dir
        if not Path(d).is_absolute() and not Path(d).exists():
            raise UsageError(f"log directory {d!r} (from the config) does not exist here; "
                             "give DIR")
    entries = list_logs(d)
    if args.json:
        print(json.dumps(entries, indent=2))
    else:
        sys.stdout.write(format_list(entries) or f"no flight logs in {d}\n")
    return 0
