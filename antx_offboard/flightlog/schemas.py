"""JSON-schema definitions of every flight-log topic (DESIGN.md "Flight log").

Every channel is written with message encoding ``json`` and schema encoding ``jsonschema`` so
Foxglove, PlotJuggler and the ``mcap`` CLI read the file without plugins. Units are in the field
names (``roll_rad``, ``vz_m_s``, ``latency_ms_p99``). The schemas stay inside the subset that
Foxglove's JSON-schema parser accepts: one ``type`` string per field (no type arrays), every
``object`` has ``properties``, arrays have typed ``items``, bytes are base64 strings with
``contentEncoding: base64``.

JSON has no NaN/Inf: the writer stores a non-finite number as ``null`` (a validator of these
logs must read ``null`` as a ``number``: tests/flightlog_fixtures.py ``schema_problems`` extends
jsonschema's Draft 2020-12 validator so). Additional properties are allowed everywhere, so a
producer may add fields; the listed ones are required and typed.

Topics and who writes them (the daemon, one dict per message):

==========================  ============================================================
``/vehicle/attitude``       attitude and body rates from telemetry (ATTITUDE)
``/vehicle/local_position`` NED position/velocity and body velocity (LOCAL_POSITION_NED)
``/vehicle/status``         armed, PX4 mode, battery, landed state (HEARTBEAT, SYS_STATUS...)
``/vehicle/params``         the vehicle parameters read at start (trim, gains, rotor geometry)
``/vehicle/actuator_outputs`` motor outputs (ACTUATOR_OUTPUT_STATUS), for identification
``/reference``              velocity/yaw reference, raw and after the command filters
``/controller``             NDI pseudo-commands, integrators, saturation flags, outer-loop cmds
``/command``                what was sent to the vehicle (output stage) incl. the injection
``/excitation``             the excitation signal value and its channel
``/experiment/phase``       experiment phase (settle/excite/recover/done/aborted)
``/safety/event``           every safety event (kind, action, value vs limit)
``/stats/loop``             control-loop statistics (rate, jitter, deadline misses, latency)
``/stats/link``             link counters
``/flight/summary``         the JSON summary of the flight, written once at the end
``/mavlink/rx`` ``/tx``     raw MAVLink bytes in both directions, for replay
==========================  ============================================================
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

__all__ = [
    "ALL_TOPICS",
    "ACTUATOR_OUTPUTS",
    "ATTITUDE",
    "COMMAND",
    "CONTROLLER",
    "EVENT_TOPICS",
    "EXCITATION",
    "JSON_SCHEMA_DIALECT",
    "LINK_STATS",
    "LOCAL_POSITION",
    "LOOP_STATS",
    "MAVLINK_RX",
    "MAVLINK_TX",
    "MESSAGE_ENCODING",
    "PARAMS",
    "PHASE",
    "RAW_TOPICS",
    "REFERENCE",
    "SAFETY_EVENT",
    "SCHEMAS",
    "SCHEMA_ENCODING",
    "STATUS",
    "SUMMARY",
    "TopicKind",
    "TopicSchema",
    "channel_name",
    "raw_message",
]

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

ATTITUDE = "/vehicle/attitude"
LOCAL_POSITION = "/vehicle/local_position"
STATUS = "/vehicle/status"
PARAMS = "/vehicle/params"
ACTUATOR_OUTPUTS = "/vehicle/actuator_outputs"
REFERENCE = "/reference"
CONTROLLER = "/controller"
COMMAND = "/command"
EXCITATION = "/excitation"
PHASE = "/experiment/phase"
SAFETY_EVENT = "/safety/event"
LOOP_STATS = "/stats/loop"
LINK_STATS = "/stats/link"
SUMMARY = "/flight/summary"
MAVLINK_RX = "/mavlink/rx"
MAVLINK_TX = "/mavlink/tx"


class TopicKind(Enum):
    """How a topic behaves in time (export and plots treat them differently)."""

    PERIODIC = "periodic"  #: sampled signal (telemetry, controller ticks, stats): resampled on request
    EVENT = "event"  #: sparse, irregular (phase changes, safety events): never resampled
    SUMMARY = "summary"  #: written once at the end
    RAW = "raw"  #: raw MAVLink bytes: exported only when asked for by name


@dataclass(frozen=True)
class TopicSchema:
    """One topic: its schema name (MCAP Schema record ``name``), JSON schema and kind."""

    topic: str
    name: str
    schema: Mapping[str, Any]
    kind: TopicKind = TopicKind.PERIODIC
    short: str = ""  #: channel name used for CSV prefixes / MAT struct names (``attitude``)
    _data: bytes = field(default=b"", repr=False, compare=False)

    @property
    def data(self) -> bytes:
        """Schema bytes as stored in the MCAP Schema record (UTF-8 JSON)."""
        return self._data

    @property
    def fields(self) -> tuple[str, ...]:
        """Top-level property names in declaration order."""
        return tuple(self.schema.get("properties", {}))


# --------------------------------------------------------------------------- builders


def _num(desc: str) -> dict[str, Any]:
    return {"type": "number", "description": desc}


def _int(desc: str) -> dict[str, Any]:
    return {"type": "integer", "description": desc}


def _str(desc: str, **extra: Any) -> dict[str, Any]:
    return {"type": "string", "description": desc, **extra}


def _bool(desc: str) -> dict[str, Any]:
    return {"type": "boolean", "description": desc}


def _obj(
    props: Mapping[str, Mapping[str, Any]],
    desc: str = "",
    *,
    required: tuple[str, ...] | None = None,
    additional: bool | Mapping[str, Any] = True,
    title: str | None = None,
) -> dict[str, Any]:
    node: dict[str, Any] = {}
    if title:
        node["title"] = title
    node["type"] = "object"
    if desc:
        node["description"] = desc
    node["properties"] = dict(props)
    node["required"] = list(props) if required is None else list(required)
    node["additionalProperties"] = additional if isinstance(additional, bool) else dict(additional)
    return node


_T_S = _num("controller time [s] (vehicle clock in lockstep, monotonic otherwise)")


def _topic(topic: str, name: str, title: str, desc: str, props: Mapping[str, Mapping[str, Any]],
           kind: TopicKind = TopicKind.PERIODIC, short: str = "",
           required: tuple[str, ...] | None = None) -> TopicSchema:
    schema = {"$schema": JSON_SCHEMA_DIALECT, "$id": f"antx-offboard:{name}"}
    schema.update(_obj(props, desc, required=required, title=title))
    data = json.dumps(schema, separators=(",", ":")).encode()
    return TopicSchema(topic, name, schema, kind, short or topic.rsplit("/", 1)[-1], data)


_AXES_INT = ("roll", "pitch", "yaw", "w", "u", "v")
_SAT = ("roll", "pitch", "yaw", "thrust", "tilt", "rates")

_schemas = [
    _topic(
        ATTITUDE, "antx_offboard.VehicleAttitude", "Vehicle attitude",
        "ZYX Euler angles and FRD body rates from telemetry",
        {
            "t_s": _T_S,
            "roll_rad": _num("roll angle phi [rad]"),
            "pitch_rad": _num("pitch angle theta [rad]"),
            "yaw_rad": _num("yaw angle psi [rad]"),
            "p_rad_s": _num("roll rate p [rad/s] (FRD)"),
            "q_rad_s": _num("pitch rate q [rad/s] (FRD)"),
            "r_rad_s": _num("yaw rate r [rad/s] (FRD)"),
        },
    ),
    _topic(
        LOCAL_POSITION, "antx_offboard.VehicleLocalPosition", "Vehicle local position",
        "NED position and velocity, and FRD body velocity (u, v, w; w positive down)",
        {
            "t_s": _T_S,
            "x_m": _num("north position [m]"),
            "y_m": _num("east position [m]"),
            "z_m": _num("down position [m]"),
            "vx_m_s": _num("north velocity [m/s]"),
            "vy_m_s": _num("east velocity [m/s]"),
            "vz_m_s": _num("down velocity [m/s]"),
            "u_m_s": _num("body forward velocity u [m/s]"),
            "v_m_s": _num("body right velocity v [m/s]"),
            "w_m_s": _num("body down velocity w [m/s]"),
        },
    ),
    _topic(
        STATUS, "antx_offboard.VehicleStatus", "Vehicle status",
        "armed state, PX4 mode, battery and landed state",
        {
            "t_s": _T_S,
            "armed": _bool("vehicle armed"),
            "custom_mode": _int("HEARTBEAT custom_mode (PX4: main_mode << 16 | sub_mode << 24)"),
            "mode": _str("PX4 mode name, e.g. OFFBOARD, AUTO.LOITER, POSCTL"),
            "system_status": _int("HEARTBEAT system_status (MAV_STATE)"),
            "battery_pct": _num("battery remaining [%]"),
            "landed_state": _int("EXTENDED_SYS_STATE landed_state (MAV_LANDED_STATE)"),
        },
    ),
    _topic(
        REFERENCE, "antx_offboard.Reference", "Reference",
        "commanded references (raw) and after the command filters (_f); body-frame velocities",
        {
            "t_s": _T_S,
            "u_m_s": _num("body forward velocity reference [m/s]"),
            "v_m_s": _num("body right velocity reference [m/s]"),
            "w_m_s": _num("body down velocity reference [m/s]"),
            "yaw_rad": _num("yaw angle reference [rad]"),
            "roll_rad": _num("roll angle command [rad] (outer-loop output, raw)"),
            "pitch_rad": _num("pitch angle command [rad] (outer-loop output, raw)"),
            "u_f_m_s": _num("filtered u reference [m/s]"),
            "v_f_m_s": _num("filtered v reference [m/s]"),
            "w_f_m_s": _num("filtered w reference [m/s]"),
            "roll_f_rad": _num("filtered roll command [rad]"),
            "pitch_f_rad": _num("filtered pitch command [rad]"),
            "yaw_f_rad": _num("filtered yaw reference [rad]"),
        },
    ),
    _topic(
        CONTROLLER, "antx_offboard.Controller", "NDI controller internals",
        "pseudo-commands nu (thesis section 4), integrator states, saturation flags, outer-loop commands",
        {
            "t_s": _T_S,
            "nu_roll": _num("roll pseudo-command [rad/s^2] (torque stage) or [rad/s] (rates stage)"),
            "nu_pitch": _num("pitch pseudo-command [rad/s^2] (torque stage) or [rad/s] (rates stage)"),
            "nu_yaw": _num("yaw pseudo-command [rad/s^2]"),
            "nu_w": _num("vertical pseudo-command [m/s^2]"),
            "integrators": _obj(
                {k: _num(f"{k} integrator state") for k in _AXES_INT},
                "integrator state per channel", required=(), additional={"type": "number"},
            ),
            "saturated": _obj(
                {k: _bool(f"{k} saturated this tick") for k in _SAT},
                "saturation flag per limit", required=(), additional={"type": "boolean"},
            ),
            "roll_cmd_rad": _num("roll angle command from the lateral velocity loop [rad]"),
            "pitch_cmd_rad": _num("pitch angle command from the longitudinal velocity loop [rad]"),
            "yaw_rate_cmd_rad_s": _num("yaw rate command [rad/s]"),
        },
    ),
    _topic(
        COMMAND, "antx_offboard.Command", "Command sent",
        "the output-stage command as sent to the vehicle, the injection INCLUDED; injection_* is "
        "the excitation part of it (rates stage: roll/pitch/yaw in rad/s; torque stage: normalized "
        "torques [-1, 1]; thrust always normalized [0, 1])",
        {
            "t_s": _T_S,
            "output": _str("output stage", enum=["rates", "torque"]),
            "roll": _num("roll rate setpoint [rad/s] (rates) or normalized roll torque (torque)"),
            "pitch": _num("pitch rate setpoint [rad/s] (rates) or normalized pitch torque (torque)"),
            "yaw": _num("yaw rate setpoint [rad/s] (rates) or normalized yaw torque (torque)"),
            "thrust": _num("normalized thrust [0, 1]"),
            "injection_roll": _num("excitation added on roll (same unit as roll)"),
            "injection_pitch": _num("excitation added on pitch (same unit as pitch)"),
            "injection_yaw": _num("excitation added on yaw (same unit as yaw)"),
            "injection_thrust": _num("excitation added on thrust (normalized)"),
        },
    ),
    _topic(
        EXCITATION, "antx_offboard.Excitation", "Excitation",
        "identification excitation signal",
        {
            "t_s": _T_S,
            "channel": _str("excited channel: roll|pitch|yaw|thrust (output injection) or "
                            "u|v|w|yaw_angle (reference injection)"),
            "value": _num("signal value in the channel's unit"),
            "phase": _str("experiment phase when sampled"),
        },
    ),
    _topic(
        PHASE, "antx_offboard.ExperimentPhase", "Experiment phase",
        "experiment phase (idle, settle, excite, recover, done, aborted)",
        {
            "t_s": _T_S,
            "experiment": _str("experiment name"),
            "phase": _str("phase name"),
            "elapsed_s": _num("time since experiment start [s]"),
        },
        kind=TopicKind.EVENT,
    ),
    _topic(
        SAFETY_EVENT, "antx_offboard.SafetyEvent", "Safety event",
        "a safety interlock event and the action taken",
        {
            "t_s": _T_S,
            "kind": _str("event kind, e.g. tilt_soft, stale_telemetry, mode_override"),
            "action": _str("action taken: NONE|WARN|HOLD|HANDBACK|LAND|STOP"),
            "value": _num("measured value (unit of the limit)"),
            "limit": _num("limit that was crossed"),
            "message": _str("human-readable message"),
        },
        kind=TopicKind.EVENT, short="event",
    ),
    _topic(
        LOOP_STATS, "antx_offboard.LoopStats", "Control loop statistics",
        "fixed-rate loop statistics over the last reporting window",
        {
            "t_s": _T_S,
            "rate_hz": _num("achieved loop rate [Hz]"),
            "period_jitter_ms_p99": _num("99th percentile of |period - nominal| [ms]"),
            "deadline_miss_pct": _num("ticks that missed their deadline [%]"),
            "latency_ms_p50": _num("telemetry-to-setpoint latency, median [ms]"),
            "latency_ms_p99": _num("telemetry-to-setpoint latency, 99th percentile [ms]"),
            "overruns": _int("ticks whose work exceeded the period (cumulative)"),
            "ticks": _int("ticks run (cumulative)"),
        },
        short="loop",
    ),
    _topic(
        LINK_STATS, "antx_offboard.LinkStats", "Link statistics",
        "MAVLink link counters (cumulative)",
        {
            "t_s": _T_S,
            "rx_msgs": _int("messages received"),
            "tx_msgs": _int("messages sent"),
            "rx_bad_crc": _int("received with a bad CRC"),
            "rx_dropped": _int("sequence gaps (lost messages)"),
            "rx_out_of_order": _int("received out of order"),
            "rx_rate_hz": _num("receive rate over the last window [Hz]"),
            "rx_accepted": _int("messages passed on (rx_msgs less every rejection below and "
                                "rx_out_of_order)"),
            "rx_bad_data": _int("byte runs that were not MAVLink frames (garbage, cut frames)"),
            "rx_duplicate": _int("frames repeating the sender's last sequence number"),
            "rx_unknown_id": _int("frames of a message id the dialect does not define"),
            "rx_other_sysid": _int("frames from another system id, not addressed to us"),
            "rx_bad_value": _int("state messages with a NaN, infinite or out-of-bound field"),
            "rx_time_backwards": _int("state messages whose time_boot went back without a "
                                      "restart"),
        },
        # the rejection counters came later: logs written before them are still valid
        required=("t_s", "rx_msgs", "tx_msgs", "rx_bad_crc", "rx_dropped", "rx_out_of_order",
                  "rx_rate_hz"),
        short="link",
    ),
    _topic(
        SUMMARY, "antx_offboard.FlightSummary", "Flight summary",
        "the JSON summary printed by `fly --json`, written once at the end",
        {
            "experiment": _str("experiment name"),
            "outcome": _str("completed|aborted|override|link_lost|interrupted"),
            "duration_s": _num("flight duration [s]"),
            "log": _str("path of this log"),
            "tracking": _obj(
                {
                    ax: _obj(
                        {
                            "rms_error": _num("RMS tracking error (unit of the axis)"),
                            "overshoot_pct": _num("overshoot [%]"),
                            "rise_time_s": _num("10-90 % rise time [s]"),
                        },
                        f"tracking metrics on {ax}", required=(),
                    )
                    for ax in ("u", "v", "w", "yaw")
                },
                "per excited axis", required=(),
            ),
            "loop": _obj(
                {
                    "rate_hz": _num("achieved loop rate [Hz]"),
                    "deadline_miss_pct": _num("deadline misses [%]"),
                    "latency_ms_p50": _num("latency median [ms]"),
                    "latency_ms_p99": _num("latency 99th percentile [ms]"),
                },
                "loop statistics over the flight", required=(),
            ),
            "safety_events": {
                "type": "array",
                "description": "safety events in order",
                "items": _obj(
                    {
                        "time_s": _num("time of the event [s]"),
                        "kind": _str("event kind"),
                        "action": _str("action taken"),
                    },
                    required=(),
                ),
            },
        },
        kind=TopicKind.SUMMARY, short="summary",
        required=("experiment", "outcome", "duration_s"),
    ),
]

_schemas += [
    _topic(
        PARAMS, "antx_offboard.VehicleParams", "Vehicle parameters",
        "the vehicle's parameters read at start: hover thrust, PX4 controller gains, rotor geometry "
        "(CA_ROTOR*), the parameters the baseline law and identification use; name -> value",
        {
            "t_s": _T_S,
            "params": {"type": "object", "description": "PX4 parameter name -> value",
                       "properties": {}, "additionalProperties": {"type": "number"}},
        },
        kind=TopicKind.EVENT, short="params",
    ),
    _topic(
        ACTUATOR_OUTPUTS, "antx_offboard.ActuatorOutputs", "Actuator outputs",
        "motor outputs as the vehicle reports them (ACTUATOR_OUTPUT_STATUS), active outputs only",
        {
            "t_s": _T_S,
            "time_usec": _int("vehicle time stamp [us]"),
            "active": _int("bitmask of the active outputs"),
            "outputs": {"type": "array", "description": "output values of the active outputs, in order",
                        "items": {"type": "number"}},
        },
        short="actuator_outputs",
    ),
]

for _dir in ("rx", "tx"):
    _schemas.append(
        _topic(
            MAVLINK_RX if _dir == "rx" else MAVLINK_TX,
            "antx_offboard.MavlinkRaw", "Raw MAVLink",
            "raw MAVLink bytes as received (/mavlink/rx) or sent (/mavlink/tx) (one datagram or frame), for replay; msgids lists "
            "the message ids of the frames found in it (framing only, not CRC-checked)",
            {
                "data_b64": _str("raw bytes, base64", contentEncoding="base64"),
                "len": _int("number of bytes"),
                "msgids": {"type": "array", "description": "MAVLink message ids of the frames",
                           "items": {"type": "integer"}},
            },
            kind=TopicKind.RAW, short=_dir, required=("data_b64", "len"),
        )
    )

#: topic -> TopicSchema, in the order above.
SCHEMAS: dict[str, TopicSchema] = {s.topic: s for s in _schemas}
ALL_TOPICS: tuple[str, ...] = tuple(SCHEMAS)
EVENT_TOPICS = frozenset(t for t, s in SCHEMAS.items() if s.kind is TopicKind.EVENT)
RAW_TOPICS = frozenset(t for t, s in SCHEMAS.items() if s.kind is TopicKind.RAW)


def channel_name(topic: str) -> str:
    """Short channel name of a topic (``/vehicle/attitude`` -> ``attitude``).

    Unknown topics: the topic path with ``/`` turned into ``_``.
    """
    s = SCHEMAS.get(topic)
    if s is not None:
        return s.short
    return topic.strip("/").replace("/", "_") or "root"


# --------------------------------------------------------------------------- raw MAVLink


def _mavlink_msgids(data: bytes) -> list[int]:
    """Message ids of the MAVLink v1/v2 frames in ``data`` (framing only, no CRC check)."""
    from ..link.framing import iter_frames  # here: readers of logs need not import pymavlink

    return [f.msgid for f in iter_frames(data, check=False)]


def raw_message(data: bytes) -> dict[str, Any]:
    """The JSON message stored on ``/mavlink/rx`` and ``/mavlink/tx`` for raw bytes."""
    import base64

    return {"data_b64": base64.b64encode(data).decode("ascii"), "len": len(data),
            "msgids": _mavlink_msgids(data)}
