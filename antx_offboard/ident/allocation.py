"""Inverting the control allocation: motor commands (ACTUATOR_OUTPUT_STATUS) -> the normalized
roll/pitch/yaw torques and collective thrust the vehicle applied; rotor geometry from the
CA_ROTOR* parameters. Pure.

The mix itself is PX4's (``antx_offboard.model.allocation``, shared with the plants). The
inversion is the least-squares solution of motors = mix @ [roll, pitch, yaw, thrust]
(exact for an invertible 4-rotor mix). Motor commands clipped at 0 or 1 give the torque that was
actually applied, not the one requested.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..model.allocation import CA_ROTOR_CT, Rotor
from .freqdomain import IdentError

__all__ = ["invert_allocation", "rotors_from_params"]


def rotors_from_params(params: Mapping[str, float],
                       where: str = "log") -> tuple[Rotor, ...]:
    """Rotor geometry from PX4's CA_ROTOR_COUNT and CA_ROTORn_PX/PY/KM[/CT] parameters."""
    if "CA_ROTOR_COUNT" not in params:
        raise IdentError(f"{where}: no CA_ROTOR_COUNT parameter (rotor geometry not logged)")
    n = int(round(float(params["CA_ROTOR_COUNT"])))
    if n < 4:
        raise IdentError(f"{where}: CA_ROTOR_COUNT = {n}: need at least 4 rotors")
    out = []
    for i in range(n):
        try:
            out.append(Rotor(float(params[f"CA_ROTOR{i}_PX"]),
                             float(params[f"CA_ROTOR{i}_PY"]),
                             float(params[f"CA_ROTOR{i}_KM"]),
                             float(params.get(f"CA_ROTOR{i}_CT", CA_ROTOR_CT))))
        except KeyError as exc:
            raise IdentError(f"{where}: parameter {exc.args[0]} missing") from None
    return tuple(out)


def invert_allocation(motors: np.ndarray, mix: np.ndarray) -> np.ndarray:
    """(k, n) motor commands -> (k, 4) normalized roll, pitch, yaw torques and thrust."""
    motors = np.atleast_2d(np.asarray(motors, dtype=float))
    if motors.shape[1] != mix.shape[0]:
        raise IdentError(f"{motors.shape[1]} motor outputs logged, the geometry has "
                         f"{mix.shape[0]} rotors")
    return np.linalg.lstsq(mix, motors.T, rcond=None)[0].T
