"""Experiment axes of the identified models (thesis section 3) mapped onto log fields.

Each axis has one actuator channel (the model input delta, on ``/command``) and the model states
as outputs, in the order of ``antx_offboard.model.statespace``:

- longitudinal: input pitch,  outputs u, q, theta
- lateral:      input roll,   outputs v, p, phi
- directional:  input yaw,    outputs r, psi
- vertical:     input thrust, outputs w
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import AntxWarning
from .schemas import ATTITUDE, COMMAND, EXCITATION, LOCAL_POSITION

__all__ = ["AXES", "CHANNEL_AXIS", "AxisSpec", "CatalogueFallbackWarning", "Output", "excited_axes",
           "experiment_record"]


@dataclass(frozen=True)
class Output:
    name: str  #: name in the identification arrays (model state + unit)
    state: str  #: model state name (``antx_offboard.model`` StateSpace.states)
    topic: str
    field: str
    angle: bool = False  #: unwrap (yaw) / plot in degrees


@dataclass(frozen=True)
class AxisSpec:
    name: str
    input: str  #: /command field of the actuator channel (roll|pitch|yaw|thrust)
    model_input: str  #: StateSpace.inputs name
    outputs: tuple[Output, ...]
    channels: frozenset[str]  #: excitation channels that excite this axis


AXES: dict[str, AxisSpec] = {
    "longitudinal": AxisSpec(
        "longitudinal", "pitch", "delta_long",
        (Output("u_m_s", "u", LOCAL_POSITION, "u_m_s"),
         Output("q_rad_s", "q", ATTITUDE, "q_rad_s"),
         Output("theta_rad", "theta", ATTITUDE, "pitch_rad", angle=True)),
        frozenset({"pitch", "u"}),
    ),
    "lateral": AxisSpec(
        "lateral", "roll", "delta_lat",
        (Output("v_m_s", "v", LOCAL_POSITION, "v_m_s"),
         Output("p_rad_s", "p", ATTITUDE, "p_rad_s"),
         Output("phi_rad", "phi", ATTITUDE, "roll_rad", angle=True)),
        frozenset({"roll", "v"}),
    ),
    "directional": AxisSpec(
        "directional", "yaw", "delta_dir",
        (Output("r_rad_s", "r", ATTITUDE, "r_rad_s"),
         Output("psi_rad", "psi", ATTITUDE, "yaw_rad", angle=True)),
        frozenset({"yaw", "yaw_angle", "r"}),
    ),
    "vertical": AxisSpec(
        "vertical", "thrust", "delta_vert",
        (Output("w_m_s", "w", LOCAL_POSITION, "w_m_s"),),
        frozenset({"thrust", "w"}),
    ),
}

#: excitation channel -> axis
CHANNEL_AXIS: dict[str, str] = {ch: ax.name for ax in AXES.values() for ch in ax.channels}


class CatalogueFallbackWarning(AntxWarning):
    """A log lacked its experiment's axis/kind/channel; they were taken from today's catalogue
    file of the same name (which may have changed since the flight)."""


def experiment_record(metadata: Mapping[str, Mapping[str, str]] | None,
                      log: object = None) -> dict[str, Any]:
    """What the log says about its experiment: the ``experiment`` metadata record (its ``yaml``
    field parsed when it holds a JSON/YAML mapping).

    A record without ``axis``/``kind``/``channel`` (the daemon logs the experiment's name only) is
    completed from the catalogue file of that name, *as it is now*, with a
    :class:`CatalogueFallbackWarning` naming ``log`` (the log's path, for the message), the fields
    taken and the file they came from. A name the catalogue does not know (or a file that no
    longer loads) leaves the record as the log has it, with a warning saying so.
    """
    import json
    import warnings

    from ..errors import ConfigError

    rec: dict[str, Any] = dict((metadata or {}).get("experiment") or {})
    raw = rec.get("yaml")
    if isinstance(raw, str) and raw.strip()[:1] in ("{", "["):
        try:
            parsed = json.loads(raw)
        except ValueError:
            parsed = None
        if isinstance(parsed, dict):
            rec = {**{k: v for k, v in parsed.items() if isinstance(v, (str, int, float))}, **rec}
    if not rec.get("name"):
        rec["name"] = ((metadata or {}).get("flight") or {}).get("experiment", "")
    missing = [k for k in ("axis", "kind", "channel", "injection") if not rec.get(k)]
    if rec.get("name") and any(k in missing for k in ("axis", "kind", "channel")):
        from ..files import load_experiment

        where = str(log) if log is not None else "a log"
        try:
            exp = load_experiment(str(rec["name"]))
        except ConfigError as exc:
            warnings.warn(f"{where}: the experiment record lacks {', '.join(missing)} and "
                          f"{rec['name']!r} cannot be read from the catalogue ({exc})",
                          CatalogueFallbackWarning, stacklevel=1)  # here: shown once per text
            return rec
        taken = {k: getattr(exp, k) for k in missing}
        rec.update(taken)
        warnings.warn(f"{where}: took {', '.join(f'{k}={v}' for k, v in taken.items())} of "
                      f"experiment {rec['name']!r} from {exp.source} as it is now (the log "
                      "does not record them)", CatalogueFallbackWarning,
                      stacklevel=1)
    return rec


def excited_axes(tables: Any, metadata: Mapping[str, Mapping[str, str]] | None = None,
                 log: object = None) -> list[str]:
    """Axes excited in this flight: from the ``/excitation`` channels, else the ``experiment``
    metadata record (``axis`` or ``channel``; see :func:`experiment_record`, ``log`` names the
    log in its warning), else every axis with ``/command`` data."""
    found: list[str] = []
    exc = tables.get(EXCITATION) if tables is not None else None
    if exc is not None and len(exc):
        ch = exc.get("channel")
        if ch is not None:
            for c in dict.fromkeys(str(v) for v in ch):
                ax = CHANNEL_AXIS.get(c)
                if ax and ax not in found:
                    found.append(ax)
    if not found and metadata:
        rec = experiment_record(metadata, log)
        ax = rec.get("axis")
        if ax in AXES:
            found.append(ax)
        elif rec.get("channel") in CHANNEL_AXIS:
            found.append(CHANNEL_AXIS[rec["channel"]])
    if not found and tables is not None and tables.get(COMMAND) is not None:
        found = list(AXES)
    return [a for a in AXES if a in found]
