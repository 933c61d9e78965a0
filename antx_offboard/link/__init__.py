"""MAVLink link to the vehicle (see DESIGN.md, "MAVLink conventions").

The only package of the project (besides the emulator's own server) that imports pymavlink, and
only its generated codec ``pymavlink.dialects.v20.common``.

- :mod:`.connection`: connection strings (MAVSDK and pymavlink styles) -> :class:`Endpoint`
- :mod:`.transport`: asyncio UDP in/out, TCP client and serial transports
- :mod:`.messages`: typed, frozen telemetry dataclasses with SI units in the field names
- :mod:`.codec`: pure bytes <-> messages codec with link-quality counters, setpoint encoders
- :mod:`.vehicle_link`: :class:`VehicleLink`, the asyncio connection object the runtime uses

The numbers (PX4 modes, MAV_CMD, MAV_RESULT, ...) are named in :mod:`antx_offboard.vocab`.

Typical use::

    link = await VehicleLink.open("udpin://0.0.0.0:14540", sysid=1, compid=191)
    hb = await link.wait_heartbeat(timeout_s=10)
    await link.set_message_interval("ATTITUDE", 250)
    link.send_rates(0.0, 0.0, 0.0, 0.41)
    ack = await link.set_mode(Px4Mode.OFFBOARD)   # from antx_offboard.vocab
"""

from .codec import Codec, CodecStats, fields_of, message_id
from .connection import Endpoint, EndpointKind, parse_endpoint
from .messages import (
    Attitude,
    AttitudeQuaternion,
    AttitudeTarget,
    AutopilotVersion,
    BatteryStatus,
    CommandAck,
    ExtendedSysState,
    Heartbeat,
    HomePosition,
    LocalPosition,
    Message,
    Odometry,
    ParamValue,
    Ping,
    RawMessage,
    StatusText,
    SysStatus,
    Timesync,
)
from .transport import Transport, TransportStats, open_transport
from .vehicle_link import (
    STAGE_FIELDS,
    CommandRejected,
    LinkStats,
    LinkTimeout,
    MessageStream,
    Subscription,
    VehicleLink,
    open_link,
    setpoint_values,
)

__all__ = [
    "STAGE_FIELDS",
    "Attitude",
    "AttitudeQuaternion",
    "AttitudeTarget",
    "AutopilotVersion",
    "BatteryStatus",
    "Codec",
    "CodecStats",
    "CommandAck",
    "CommandRejected",
    "Endpoint",
    "EndpointKind",
    "ExtendedSysState",
    "Heartbeat",
    "HomePosition",
    "LinkStats",
    "LinkTimeout",
    "LocalPosition",
    "Message",
    "MessageStream",
    "Odometry",
    "ParamValue",
    "Ping",
    "RawMessage",
    "StatusText",
    "Subscription",
    "SysStatus",
    "Timesync",
    "Transport",
    "TransportStats",
    "VehicleLink",
    "fields_of",
    "message_id",
    "open_link",
    "open_transport",
    "parse_endpoint",
    "setpoint_values",
]
