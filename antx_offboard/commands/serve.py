"""``antx-offboard serve`` (the service on the companion computer), and ``status`` / ``select``
(talk to a running service over its Unix socket)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import UsageError
from .fly import add_live_arguments, add_signing_arguments, apply_signing_arguments, live_endpoint

__all__ = ["register"]


def _socket_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--socket", type=Path, metavar="PATH",
                   help="the service's Unix socket (default $XDG_RUNTIME_DIR/antx-offboard.sock, "
                        "else <log dir>/antx-offboard.sock)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="run as a service: always connected and logging, experiments when the pilot switches to OFFBOARD",
        description=(
            "Connect to the vehicle (reconnecting with back-off), log every flight (arm to disarm) "
            "to its own MCAP, stream hold setpoints from the baseline law while the vehicle is "
            "airborne, and run the selected experiment when the pilot switches to OFFBOARD, then "
            "return to the mode it came from. Never arms or takes off by itself. The experiment is "
            "chosen from the ground station (parameters ANTX_EXP, ANTX_AMP, ANTX_LAW, ANTX_OUT of "
            "component 191) or with `antx-offboard select NAME`. Runs under systemd "
            "(Type=notify, watchdog): see systemd/antx-offboard.service."
        ),
    )
    p.add_argument("--config", type=Path, metavar="PATH", help="config YAML (default configs/default.yaml)")
    p.add_argument("--model", type=Path, metavar="PATH", help="model YAML (default configs/models/antx.yaml)")
    p.add_argument("--connect", metavar="URL",
                   help="vehicle connection (default: config link.connect, else udpin://0.0.0.0:14540)")
    p.add_argument("--log-dir", type=Path, metavar="DIR", help="flight log directory (default config log.dir)")
    p.add_argument("--experiment", "-e", metavar="NAME", default="doublet_u",
                   help="experiment selected at start (default doublet_u)")
    p.add_argument("--lockstep", action="store_true", help="the vehicle is a lockstep simulator (bench)")
    _socket_arg(p)
    add_live_arguments(p)
    add_signing_arguments(p)
    p.set_defaults(func=_serve)

    s = sub.add_parser("status", help="print the state of a running `serve`",
                       description="Ask a running `antx-offboard serve` for its state (Unix socket).")
    _socket_arg(s)
    s.add_argument("--log-dir", type=Path, metavar="DIR", help="the service's log directory (socket fallback)")
    s.add_argument("--json", action="store_true", help="print the whole state as JSON")
    s.set_defaults(func=_status)

    c = sub.add_parser("select", help="select the experiment a running `serve` flies next",
                       description="Select the experiment of a running `antx-offboard serve` "
                                   "(as the ground station's PARAM_SET ANTX_EXP).")
    c.add_argument("name", help="catalogue experiment name (see `antx-offboard experiments`)")
    _socket_arg(c)
    c.add_argument("--log-dir", type=Path, metavar="DIR", help="the service's log directory (socket fallback)")
    c.set_defaults(func=_select)


def _socket_path(args: argparse.Namespace, log_dir: Path | None = None) -> Path:
    from ..runtime.service import default_socket_path

    if args.socket is not None:
        return args.socket
    return default_socket_path(log_dir or args.log_dir or Path("logs"))


def _serve(args: argparse.Namespace) -> int:
    from ..files import experiment_names, load_config, load_model
    from ..link.connection import parse_endpoint
    from ..paths import default_model_path
    from ..runtime.service import ServeOptions, serve

    live = live_endpoint(args)
    cfg = apply_signing_arguments(args, load_config(args.config))
    model_path = args.model or default_model_path()
    model = load_model(model_path)
    names = experiment_names()
    if args.experiment not in names:
        raise UsageError(f"--experiment: unknown '{args.experiment}' (known: {', '.join(names)})")
    connect = args.connect or cfg.link.connect or "udpin://0.0.0.0:14540"
    parse_endpoint(connect)
    log_dir = args.log_dir if args.log_dir is not None else Path(cfg.log.dir)
    return serve(ServeOptions(
        config=cfg, model=model, model_path=str(model_path), connect=connect, log_dir=log_dir,
        socket_path=_socket_path(args, log_dir), experiment=args.experiment, live=live,
        lockstep=args.lockstep, command_line=" ".join(["antx-offboard", *sys.argv[1:]])))


def _status(args: argparse.Namespace) -> int:
    from ..runtime.service import request

    st = request(_socket_path(args), {"cmd": "status"})
    if args.json:
        print(json.dumps(st, indent=2))
        return 0 if st.get("ok") else 1
    if not st.get("ok"):
        raise UsageError(f"status: {st.get('error')}")
    v = st.get("vehicle") or {}
    veh = (f"vehicle {v.get('mode')}, {'armed' if v.get('armed') else 'disarmed'}"
           + (", in air" if v.get("in_air") else "")) if v else "no vehicle"
    print(f"{st['state']}: {st['experiment']} selected; {veh}; "
          f"{st['experiments_run']} experiment(s) run, {st['flights']} flight(s)")
    if st.get("last"):
        print(f"  last: {st['last'].get('experiment')} {st['last'].get('outcome')}")
    return 0


def _select(args: argparse.Namespace) -> int:
    from ..runtime.service import request

    st = request(_socket_path(args), {"cmd": "select", "name": args.name})
    if not st.get("ok"):
        raise UsageError(f"select: {st.get('error')}")
    print(f"selected {st['experiment']} ({st['state']})")
    return 0
