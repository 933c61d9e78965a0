"""Quad-X control allocation from the CA_ROTOR* parameters, and its inversion: motor commands
(ACTUATOR_OUTPUT_STATUS) -> the normalized roll/pitch/yaw torques and collective thrust the
vehicle applied. Pure.

The mix follows PX4 (src/modules/control_allocator, ActuatorEffectivenessRotors and
ControlAllocationPseudoInverse::normalizeControlAllocationMatrix): effectiveness rows
roll = -CT py, pitch = CT px, yaw = CT KM, thrust z = -CT per rotor (axis (0, 0, -1)); the
pseudo-inverse's roll and pitch columns share the scale sqrt(max(|c_roll|², |c_pitch|²) / (n/2)),
yaw is divided by its largest element, thrust by its mean absolute element. Written here (a few
lines of numpy) because the core may not depend on the simulator's copy.

The inversion is the least-squares solution of motors = mix @ [roll, pitch, yaw, thrust]
(exact for an invertible 4-rotor mix). Motor commands clipped at 0 or 1 give the torque that was
actually applied, not the one requested.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .freqdomain import IdentError

__all__ = ["RotorGeometry", "allocation_matrix", "invert_allocation", "rotors_from_params"]


@dataclass(frozen=True)
class RotorGeometry:
    """One rotor: position in body FRD [m], moment ratio KM [m], thrust coefficient CT."""

    px: float
    py: float
    km: float
    ct: float = 6.5


def rotors_from_params(params: Mapping[str, float],
                       where: str = "log") -> tuple[RotorGeometry, ...]:
    """Rotor geometry from PX4's CA_ROTOR_COUNT and CA_ROTORn_PX/PY/KM[/CT] parameters."""
    if "CA_ROTOR_COUNT" not in params:
        raise IdentError(f"{where}: no CA_ROTOR_COUNT parameter (rotor geometry not logged)")
    n = int(round(float(params["CA_ROTOR_COUNT"])))
    if n < 4:
        raise IdentError(f"{where}: CA_ROTOR_COUNT = {n}: need at least 4 rotors")
    out = []
    for i in range(n):
        try:
            out.append(RotorGeometry(float(params[f"CA_ROTOR{i}_PX"]),
                                     float(params[f"CA_ROTOR{i}_PY"]),
                                     float(params[f"CA_ROTOR{i}_KM"]),
                                     float(params.get(f"CA_ROTOR{i}_CT", 6.5))))
        except KeyError as exc:
            raise IdentError(f"{where}: parameter {exc.args[0]} missing") from None
    return tuple(out)


def allocation_matrix(rotors: Sequence[RotorGeometry]) -> np.ndarray:
    """n x 4 PX4-normalized mix: motor commands per unit (roll, pitch, yaw, thrust)."""
    n = len(rotors)
    b = np.zeros((4, n))
    for i, r in enumerate(rotors):
        b[:, i] = (-r.ct * r.py, r.ct * r.px, r.ct * r.km, -r.ct)
    m = np.linalg.pinv(b)  # n x 4
    out = np.zeros((n, 4))
    s_rp = np.sqrt(max(m[:, 0] @ m[:, 0], m[:, 1] @ m[:, 1]) / (n / 2.0))
    if s_rp > 1e-12:
        out[:, 0:2] = m[:, 0:2] / s_rp
    s_y = float(np.max(m[:, 2]))
    if s_y > 1e-12:
        out[:, 2] = m[:, 2] / s_y
    col = m[:, 3]
    nz = np.abs(col) > 1e-12
    out[:, 3] = -col / (np.abs(col).sum() / max(1, int(nz.sum())))
    out[np.abs(out) < 1e-3] = 0.0
    return out


def invert_allocation(motors: np.ndarray, mix: np.ndarray) -> np.ndarray:
    """(k, n) motor commands -> (k, 4) normalized roll, pitch, yaw torques and thrust."""
    motors = np.atleast_2d(np.asarray(motors, dtype=float))
    if motors.shape[1] != mix.shape[0]:
        raise IdentError(f"{motors.shape[1]} motor outputs logged, the geometry has "
                         f"{mix.shape[0]} rotors")
    return np.linalg.lstsq(mix, motors.T, rcond=None)[0].T
