"""PX4 multicopter control allocation: normalized torque and thrust -> motor commands. Pure.

One implementation for its two users: the plants (``sim``: motor commands from torques) and the
identification (``ident.allocation``: torques back from logged motor commands).

PX4 src/modules/control_allocator: ``ActuatorEffectivenessRotors`` builds the effectiveness
matrix from the CA_ROTORn_* parameters (rotor axis (0, 0, -1), thrust coefficient CT, moment
ratio KM)::

    moment_i = CT * (position_i x axis) - CT * KM_i * axis      thrust_i = CT * axis

``ControlAllocationPseudoInverse`` takes its pseudo-inverse and normalizes it
(normalizeControlAllocationMatrix, ``_normalize_rpy`` for multicopters): roll and pitch columns
by one common scale sqrt(max(|col_roll|^2, |col_pitch|^2) / (n/2)), yaw by its largest element,
thrust by the mean absolute element; elements below 1e-3 are zeroed. Motor commands are then
``mix @ [roll, pitch, yaw, thrust]`` clipped to [0, 1] (PX4's sequential desaturation, which
trades yaw for roll/pitch near saturation, is not modelled: plain clipping).

Airframe 10040_sihsim_quadx ("Square quadrotor X PX4 numbering"): rotors at (+-1, +-1) with
KM +0.05 (rotors 0, 1) and -0.05 (rotors 2, 3); CA_ROTORn_CT is PX4's default 6.5 (a common CT
cancels in the normalization).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["CA_ROTOR_CT", "QUADX_10040", "Rotor", "allocation_matrix", "effectiveness_matrix",
           "mix", "rotor_params"]

#: PX4's default CA_ROTORn_CT [N per unit command, nominal].
CA_ROTOR_CT = 6.5


@dataclass(frozen=True)
class Rotor:
    """One CA_ROTORn_*: position in body FRD [m] (PX, PY), moment ratio KM [m], thrust
    coefficient CT."""

    px: float
    py: float
    km: float
    ct: float = CA_ROTOR_CT


#: Airframe 10040_sihsim_quadx (PX4 quad-X numbering: front-right, rear-left, front-left, rear-right).
QUADX_10040: tuple[Rotor, ...] = (Rotor(1.0, 1.0, 0.05), Rotor(-1.0, -1.0, 0.05),
                                  Rotor(1.0, -1.0, -0.05), Rotor(-1.0, 1.0, -0.05))


def effectiveness_matrix(rotors: Sequence[Rotor]) -> np.ndarray:
    """PX4's 6 x n effectiveness (rows: roll, pitch, yaw moment, thrust x, y, z)."""
    b = np.zeros((6, len(rotors)))
    for i, r in enumerate(rotors):
        # position x axis with axis (0, 0, -1): (-py, px, 0); -KM*axis adds +KM on yaw
        b[0, i] = -r.ct * r.py
        b[1, i] = r.ct * r.px
        b[2, i] = r.ct * r.km
        b[5, i] = -r.ct
    return b


def allocation_matrix(rotors: Sequence[Rotor] = QUADX_10040) -> np.ndarray:
    """n x 4 mix: motor commands per unit normalized (roll, pitch, yaw, thrust), PX4-normalized.

    The thrust column is for the collective thrust magnitude (PX4's thrust setpoint z = -thrust).
    """
    n = len(rotors)
    m = np.linalg.pinv(effectiveness_matrix(rotors))          # n x 6
    s_rp = np.sqrt(max(m[:, 0] @ m[:, 0], m[:, 1] @ m[:, 1]) / (n / 2.0))
    out = np.zeros((n, 4))
    if s_rp > 1e-12:
        out[:, 0] = m[:, 0] / s_rp
        out[:, 1] = m[:, 1] / s_rp
    s_y = m[:, 2].max()
    if s_y > 1e-12:
        out[:, 2] = m[:, 2] / s_y
    col = m[:, 5]
    nz = np.abs(col) > 1e-12
    s_t = np.abs(col).sum() / max(1, int(nz.sum()))
    out[:, 3] = -col / s_t
    out[np.abs(out) < 1e-3] = 0.0
    return out


def mix(matrix: tuple[tuple[float, float, float, float], ...], roll: float, pitch: float, yaw: float,
        thrust: float) -> tuple[float, ...]:
    """Motor commands in [0, 1] for normalized torques [-1, 1] and thrust [0, 1] (plain floats)."""
    out = []
    for a, b, c, d in matrix:
        u = a * roll + b * pitch + c * yaw + d * thrust
        out.append(min(1.0, max(0.0, u)))
    return tuple(out)


def rotor_params(rotors: Sequence[Rotor] = QUADX_10040) -> dict[str, float]:
    """The CA_ROTOR* parameters of ``rotors`` (name -> value), as PX4 serves them."""
    out: dict[str, float] = {"CA_ROTOR_COUNT": float(len(rotors))}
    for i, r in enumerate(rotors):
        out[f"CA_ROTOR{i}_PX"] = r.px
        out[f"CA_ROTOR{i}_PY"] = r.py
        out[f"CA_ROTOR{i}_PZ"] = 0.0      # the rotors' plane: PX4's default, every quad here
        out[f"CA_ROTOR{i}_KM"] = r.km
        out[f"CA_ROTOR{i}_CT"] = r.ct
    return out
