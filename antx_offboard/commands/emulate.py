"""``antx-offboard emulate``: the bundled PX4-like vehicle on PX4 SITL's MAVLink ports."""

from __future__ import annotations

import argparse
import math

from ..errors import UsageError

__all__ = ["register", "run"]

EPILOG = """\
ports (as PX4 SITL): the offboard link binds 127.0.0.1:14580 and sends to --offboard-port
(14540); the ground-station link binds 18570 and sends to --gcs-port (14550). Both answer
whoever talks to them. Use --bind-offboard-port 0 --bind-gcs-port 0 for free ports: the
"ready" JSON line on stdout tells which were bound.

faults (times in simulated seconds, LINK = offboard|gcs|all, default offboard):
  loss:PCT[:LINK]  delay:MS[:LINK]  drop:START_S:DURATION_S[:LINK]  corrupt:PCT[:LINK]
  battery_sag:T_S:PCT  gust:T_S:SPEED_M_S:DURATION_S[:FROM_DEG]  mode_switch:T_S:MODE
wind: SPEED_M_S[@FROM_DEG][,turb=SIGMA_M_S], e.g. 3@270

vehicles (--vehicle):
  antx       the identified ANT-X model (--model, default configs/models/antx.yaml); --mismatch
             draws every derivative from N(value, (SIGMAS*sigma)^2)
  sih_quadx  PX4 SIH's default quadrotor (airframe 10040) as physics: 1 kg, 4 x 5 N rotors on
             0.2 m arms, 50 ms motors, PX4 default rate loop, MPC_THR_HOVER 0.5; its PX4 streams
             ATTITUDE at most ~230 Hz, LOCAL_POSITION_NED ~130 Hz, ignores
             SET_ACTUATOR_CONTROL_TARGET. --mismatch scales mass, inertia, SIH_T_MAX and
             SIH_T_TAU by 1 + SIGMAS * 5 % * N(0, 1) each. --model is an error.
"""


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}")
    return vals  # type: ignore[return-value]


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range: {v}")
    return v


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "emulate", help="run the bundled PX4-like MAVLink vehicle (SITL ports)",
        description="PX4-like quadrotor emulator: the identified ANT-X model behind PX4's MAVLink "
                    "interface, modes, arming and offboard rules. Runs until SIGINT/SIGTERM.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicle", choices=("antx", "sih_quadx"), default="antx",
                   help="emulated vehicle (default antx; see below)")
    p.add_argument("--model", metavar="PATH",
                   help="antx vehicle: model YAML (default: configs/models/antx.yaml)")
    p.add_argument("--lockstep", action="store_true",
                   help="step physics only when the controller answers (deterministic, as fast as possible)")
    p.add_argument("--rate", type=float, default=250.0, metavar="HZ", help="physics rate (default 250)")
    p.add_argument("--seed", type=int, default=0, help="seed for noise, mismatch, turbulence, faults")
    p.add_argument("--mismatch", type=float, default=0.0, metavar="SIGMAS",
                   help="fly a model with parameters drawn from N(value, (SIGMAS*sigma)^2)")
    p.add_argument("--wind", metavar="SPEC", help="steady wind, e.g. 3@270[,turb=0.5]")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help="inject a fault (repeatable)")
    p.add_argument("--offboard-port", type=_port, default=14540, metavar="PORT",
                   help="port the offboard link sends to (default 14540)")
    p.add_argument("--gcs-port", type=_port, default=14550, metavar="PORT",
                   help="port the ground-station link sends to (default 14550)")
    p.add_argument("--bind-offboard-port", type=_port, default=14580, metavar="PORT",
                   help="local port of the offboard link (default 14580, 0 = free port)")
    p.add_argument("--bind-gcs-port", type=_port, default=18570, metavar="PORT",
                   help="local port of the ground-station link (default 18570, 0 = free port)")
    p.add_argument("--home", type=_home, default=(47.397742, 8.545594, 488.0), metavar="LAT,LON,ALT",
                   help="EKF origin / home (default PX4 SITL's 47.397742,8.545594,488)")
    p.add_argument("--lockstep-timeout", type=float, default=1.0, metavar="S",
                   help="lockstep: free-run after this many wall seconds without a setpoint (default 1)")
    p.add_argument("--start-hold", type=float, default=None, metavar="S",
                   help="lockstep: the t = 0 frame waits this many wall seconds for a first setpoint "
                        "(default: --lockstep-timeout)")
    p.add_argument("--free-run-speed", type=float, default=1.0, metavar="X",
                   help="lockstep: clock speed (x real time) while nobody is waited for: not in OFFBOARD "
                        "and no controller streaming (default 1: real time)")
    p.add_argument("--stats-interval", type=float, default=0.0, metavar="S",
                   help="print a JSON stats line every S wall seconds (default: only on exit)")
    p.add_argument("--control-stdin", action="store_true",
                   help="read control lines on stdin: 'fault SPEC', 'clear', 'stats', 'stop'")
    p.add_argument("--no-forwarding", action="store_true", help="do not forward messages between links")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: sign what the vehicle sends, refuse unsigned setpoints and "
                        "commands (HEARTBEAT and RADIO_STATUS are taken unsigned, as PX4); FILE holds "
                        "64 hex characters on one line, mode 0600")
    p.add_argument("--require-signed", action=argparse.BooleanOptionalAction, default=True,
                   help="with --signing-key: refuse unsigned messages (default; --no-require-signed "
                        "takes them and still signs)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..emulator.faults import parse_fault, parse_wind
    from ..emulator.server import EmulatorConfig, run_blocking

    # validate specs before anything binds a socket
    try:
        for spec in args.fault:
            parse_fault(spec)
        if args.wind:
            parse_wind(args.wind)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.vehicle == "sih_quadx" and args.model:
        raise UsageError("--model sets the antx vehicle's truth; sih_quadx is physics")
    if not (0.01 <= args.lockstep_timeout <= 60):
        raise UsageError("--lockstep-timeout must be in [0.01, 60] s")
    if args.start_hold is not None and not (0.01 <= args.start_hold <= 600):
        raise UsageError("--start-hold must be in [0.01, 600] s")
    if not (0.1 <= args.free_run_speed <= 1000):
        raise UsageError("--free-run-speed must be in [0.1, 1000] (x real time)")
    if args.signing_key:
        from ..link.signing import load_key

        load_key(args.signing_key)      # a bad key file fails here, before anything binds
    cfg = EmulatorConfig(
        model_path=args.model, vehicle=args.vehicle, lockstep=args.lockstep, rate_hz=args.rate, seed=args.seed,
        mismatch_sigmas=args.mismatch, wind=args.wind, faults=tuple(args.fault),
        offboard_port=args.offboard_port, gcs_port=args.gcs_port,
        bind_offboard_port=args.bind_offboard_port, bind_gcs_port=args.bind_gcs_port,
        home=args.home, lockstep_timeout_s=args.lockstep_timeout, free_run_speed=args.free_run_speed, start_hold_s=args.start_hold, stats_interval_s=args.stats_interval,
        control_stdin=args.control_stdin, forwarding=not args.no_forwarding,
        signing_key=args.signing_key, require_signed=args.require_signed)
    return run_blocking(cfg)
