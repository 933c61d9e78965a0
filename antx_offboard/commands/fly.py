"""``antx-offboard fly``: engage offboard, run an experiment under the NDI controller, hand back."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import UsageError

__all__ = ["add_live_arguments", "add_signing_arguments", "apply_signing_arguments", "live_endpoint",
           "register"]


def add_signing_arguments(p: argparse.ArgumentParser) -> None:
    """``--signing-key FILE``, ``--require-signed/--no-require-signed`` (``fly`` and ``serve``)."""
    g = p.add_argument_group("MAVLink 2 signing")
    g.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="sign what we send and verify what we receive with this key (64 hex "
                        "characters on one line, mode 0600; default: config link.signing_key)")
    g.add_argument("--require-signed", action=argparse.BooleanOptionalAction, default=None,
                   help="with a key: refuse unsigned vehicle messages (default: config "
                        "link.require_signed, true)")


def apply_signing_arguments(args: argparse.Namespace, cfg: Any) -> Any:
    """``cfg`` with the signing options of ``args``; the key file is read once here, so a bad
    one fails before anything is opened (one-line error naming the file)."""
    from ..link.vehicle_link import signing_from_config

    lk = cfg.link
    if args.signing_key is not None:
        lk = replace(lk, signing_key=str(args.signing_key))
    if args.require_signed is not None:
        if not lk.signing_key:
            raise UsageError("--require-signed/--no-require-signed need a signing key (--signing-key)")
        lk = replace(lk, require_signed=bool(args.require_signed))
    signing_from_config(lk)
    return replace(cfg, link=lk)


def add_live_arguments(p: argparse.ArgumentParser) -> None:
    """``--live``, ``--live-host``, ``--live-port`` (shared by ``fly`` and ``serve``)."""
    g = p.add_argument_group("live view (Foxglove WebSocket)")
    g.add_argument("--live", action="store_true",
                   help="publish the flight-log channels live to Foxglove (ws://HOST:PORT)")
    g.add_argument("--live-host", metavar="HOST",
                   help="address the live view binds (default 127.0.0.1: this machine only)")
    g.add_argument("--live-port", type=int, metavar="PORT", help="live view port (default 8765)")


def live_endpoint(args: argparse.Namespace) -> tuple[str, int] | None:
    """``(host, port)`` of ``--live``, None without it; ``--live-host/--live-port`` alone is an error."""
    from ..flightlog.live import DEFAULT_HOST, DEFAULT_PORT

    if not args.live:
        if args.live_host is not None or args.live_port is not None:
            raise UsageError("--live-host/--live-port need --live")
        return None
    port = DEFAULT_PORT if args.live_port is None else args.live_port
    if not 0 <= port <= 65535:
        raise UsageError(f"--live-port: {port} is not a TCP port (0..65535)")
    return (args.live_host or DEFAULT_HOST, port)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fly",
        help="fly an experiment in OFFBOARD under the NDI controller (bundled emulator by default)",
        description=(
            "Connect to a PX4 vehicle (or start the bundled emulator), engage OFFBOARD, run the "
            "experiment's phases under the NDI controller with every safety interlock live, hand "
            "back to AUTO.LOITER and write an MCAP flight log. Without --connect the bundled "
            "emulator is started on free ports and flown (take-off and landing included)."
        ),
    )
    p.add_argument("--experiment", "-e", required=True, metavar="NAME",
                   help="catalogue name (see `antx-offboard experiments`) or a YAML path")
    p.add_argument("--connect", metavar="URL",
                   help="vehicle connection, e.g. udpin://0.0.0.0:14540, udpin:0.0.0.0:14540, "
                        "tcp://host:5760, serial:///dev/ttyACM0:921600 (default: bundled emulator)")
    p.add_argument("--config", type=Path, metavar="PATH", help="config YAML (default configs/default.yaml)")
    p.add_argument("--model", type=Path, metavar="PATH", help="model YAML (default configs/models/antx.yaml)")
    p.add_argument("--output", choices=("rates", "torque"), help="output stage (default from config: rates)")
    p.add_argument("--controller", choices=("ndi", "baseline"),
                   help="the law that flies the experiment (default from config controller.law: ndi); "
                        "take-off and climb always fly under the baseline")
    p.add_argument("--rate", type=float, metavar="HZ", help="control rate [Hz] (default from config: 250)")
    p.add_argument("--force", action="store_true",
                   help="fly the NDI even when the pre-flight analysis of the model and gains finds the "
                        "loop unstable or without margin (the loss-of-control guard stays on)")
    p.add_argument("--takeoff", action=argparse.BooleanOptionalAction, default=None,
                   help="arm and climb under the controller (default: on for the bundled emulator, "
                        "off with --connect: then wait for the operator to have it airborne in POSCTL/LOITER)")
    p.add_argument("--altitude", type=float, metavar="M", help="take-off height above the ground [m]")
    p.add_argument("--land", action=argparse.BooleanOptionalAction, default=None,
                   help="land and wait for disarm after handing back (default: as --takeoff)")
    p.add_argument("--lockstep", action="store_true",
                   help="the vehicle is a lockstep simulator (physics steps when the controller "
                        "answers; fast, deterministic): run on its clock. Starts the bundled emulator "
                        "in lockstep; with --connect, the simulator must be in lockstep too")
    p.add_argument("--log-dir", type=Path, metavar="DIR", help="flight log directory (default logs/)")
    p.add_argument("--json", action="store_true", help="print one JSON summary at the end instead of the live display")
    add_live_arguments(p)
    add_signing_arguments(p)
    g = p.add_argument_group("bundled emulator (ignored with --connect)")
    g.add_argument("--vehicle", choices=("antx", "sih_quadx"),
                   help="emulated vehicle (default antx; see `antx-offboard emulate --help`)")
    g.add_argument("--seed", type=int, default=1, help="emulator noise seed (default 1)")
    g.add_argument("--gcs-port", type=int, metavar="PORT",
                   help="UDP port the emulator's ground-station link sends to (default 14550, where "
                        "QGroundControl listens)")
    g.add_argument("--mismatch", type=float, metavar="SIGMAS", help="fly a model perturbed by this many sigmas")
    g.add_argument("--truth", type=Path, metavar="PATH",
                   help="antx vehicle: the model YAML the emulator flies as its truth (default: --model)")
    g.add_argument("--wind", metavar="SPEC", help="emulator wind spec (see `antx-offboard emulate --help`)")
    g.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="emulator fault spec, repeatable (see `antx-offboard emulate --help`)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..files import load_config, load_experiment, load_model
    from ..paths import default_model_path
    from ..runtime.daemon import FlyOptions, fly

    live = live_endpoint(args)
    cfg = load_config(args.config)
    model = load_model(args.model or default_model_path())
    if args.truth is not None:
        if args.vehicle == "sih_quadx":
            raise UsageError("--truth sets the antx vehicle's model; sih_quadx is physics")
        load_model(args.truth)   # a bad truth file fails here, with its name
    experiment = load_experiment(args.experiment)
    ctl = cfg.controller
    if args.output:
        ctl = replace(ctl, output=args.output)
    if args.rate is not None:
        if not 10.0 <= args.rate <= 2000.0:
            raise UsageError(f"--rate: {args.rate:g} Hz is outside 10..2000 Hz")
        ctl = replace(ctl, rate_hz=float(args.rate))
    cfg = apply_signing_arguments(args, replace(cfg, controller=ctl))
    connect = args.connect if args.connect is not None else (cfg.link.connect or None)
    if connect is not None:
        from ..link.connection import parse_endpoint

        parse_endpoint(connect)  # bad strings fail here, before anything is opened or sent
    embedded = connect is None
    takeoff = args.takeoff if args.takeoff is not None else embedded
    land = args.land if args.land is not None else takeoff
    altitude = args.altitude if args.altitude is not None else cfg.vehicle.takeoff_altitude_m
    if not 0.5 <= altitude <= 50.0:
        raise UsageError(f"--altitude: {altitude:g} m is outside 0.5..50 m")
    log_dir = args.log_dir if args.log_dir is not None else Path(cfg.log.dir)
    emulator_args: list[str] = ["--seed", str(args.seed)]
    if args.gcs_port is not None:
        if not 1 <= args.gcs_port <= 65535:
            raise UsageError(f"--gcs-port: {args.gcs_port} is not a UDP port (1..65535)")
        emulator_args += ["--gcs-port", str(args.gcs_port)]
    if args.vehicle is not None:
        emulator_args += ["--vehicle", args.vehicle]
    if args.mismatch is not None:
        emulator_args += ["--mismatch", str(args.mismatch)]
    if args.wind:
        emulator_args += ["--wind", args.wind]
    for f in args.fault:
        emulator_args += ["--fault", f]
    if cfg.link.signing_key:
        # the bundled emulator signs with the same key (its own process: an absolute path)
        emulator_args += ["--signing-key", str(Path(cfg.link.signing_key).resolve())]
    opts = FlyOptions(
        config=cfg,
        model=model,
        model_path=str(args.model or default_model_path()),
        experiment=experiment,
        connect=connect,
        takeoff=takeoff,
        land=land,
        altitude_m=altitude,
        lockstep=args.lockstep,
        log_dir=log_dir,
        json_output=args.json,
        emulator_args=tuple(emulator_args),
        command_line=" ".join(["antx-offboard", *sys.argv[1:]]),
        law=args.controller or cfg.controller.law,
        force=args.force,
        live=live,
        # the antx vehicle flies a model as its truth; sih_quadx is physics (no --model)
        emulator_model=None if args.vehicle == "sih_quadx" else str(args.truth or args.model or default_model_path()),
    )
    return fly(opts)
