"""The emulator's parameter server: the PX4 parameters it actually uses, with PX4's defaults.

The table and its PX4 wire encoding (INT32 bytewise) are ``antx_offboard.params_table``.
"""

from __future__ import annotations

from ..params_table import INT32, REAL32, Param, ParamServer

__all__ = ["INT32", "REAL32", "Param", "ParamServer", "default_params", "rotor_params", "sih_params"]


def default_params(hover_thrust: float) -> list[Param]:
    """PX4 v1.14 defaults; MPC_THR_HOVER is the emulated vehicle's own hover thrust."""
    r = REAL32
    i = INT32
    return [
        Param("COM_OF_LOSS_T", 1.0, r, 0.0, 60.0),
        Param("COM_OBL_RC_ACT", 0, i, 0, 7),
        Param("COM_DISARM_LAND", 2.0, r, -1.0, 20.0),
        Param("COM_DISARM_PRFLT", 10.0, r, -1.0, 30.0),
        Param("COM_RC_IN_MODE", 4, i, 0, 4),
        Param("MIS_TAKEOFF_ALT", 2.5, r, 0.0, 100.0),
        Param("NAV_MC_ALT_RAD", 0.8, r, 0.05, 200.0),
        Param("RTL_RETURN_ALT", 30.0, r, 0.0, 150.0),
        Param("MPC_THR_HOVER", round(hover_thrust, 2), r, 0.1, 0.8),
        Param("MPC_THR_MIN", 0.12, r, 0.05, 1.0),
        Param("MPC_THR_MAX", 1.0, r, 0.0, 1.0),
        Param("MPC_TILTMAX_AIR", 45.0, r, 20.0, 89.0),
        Param("MPC_XY_P", 0.95, r, 0.0, 2.0),
        Param("MPC_Z_P", 1.0, r, 0.0, 2.0),
        Param("MPC_XY_VEL_P_ACC", 1.8, r, 1.2, 5.0),
        Param("MPC_XY_VEL_I_ACC", 0.4, r, 0.0, 60.0),
        Param("MPC_XY_VEL_D_ACC", 0.2, r, 0.1, 2.0),
        Param("MPC_Z_VEL_P_ACC", 4.0, r, 2.0, 15.0),
        Param("MPC_Z_VEL_I_ACC", 2.0, r, 0.2, 3.0),
        Param("MPC_Z_VEL_D_ACC", 0.0, r, 0.0, 2.0),
        Param("MPC_XY_VEL_MAX", 12.0, r, 0.0, 20.0),
        Param("MPC_Z_VEL_MAX_UP", 3.0, r, 0.5, 8.0),
        Param("MPC_Z_VEL_MAX_DN", 1.5, r, 0.5, 4.0),
        Param("MPC_TKO_SPEED", 1.5, r, 1.0, 5.0),
        Param("MPC_LAND_SPEED", 0.7, r, 0.6, 10.0),
        Param("MC_ROLL_P", 6.5, r, 0.0, 12.0),
        Param("MC_PITCH_P", 6.5, r, 0.0, 12.0),
        Param("MC_YAW_P", 2.8, r, 0.0, 5.0),
        Param("MC_YAW_WEIGHT", 0.4, r, 0.0, 1.0),
        Param("MC_ROLLRATE_MAX", 220.0, r, 0.0, 1800.0),
        Param("MC_PITCHRATE_MAX", 220.0, r, 0.0, 1800.0),
        Param("MC_YAWRATE_MAX", 200.0, r, 0.0, 1800.0),
        Param("MC_ROLLRATE_P", 0.15, r, 0.01, 0.5),
        Param("MC_ROLLRATE_I", 0.2, r, 0.0, 10.0),
        Param("MC_ROLLRATE_D", 0.003, r, 0.0, 0.01),
        Param("MC_ROLLRATE_K", 1.0, r, 0.01, 5.0),
        Param("MC_RR_INT_LIM", 0.3, r, 0.0, 1.0),
        Param("MC_PITCHRATE_P", 0.15, r, 0.01, 0.6),
        Param("MC_PITCHRATE_I", 0.2, r, 0.0, 10.0),
        Param("MC_PITCHRATE_D", 0.003, r, 0.0, 0.01),
        Param("MC_PITCHRATE_K", 1.0, r, 0.01, 5.0),
        Param("MC_PR_INT_LIM", 0.3, r, 0.0, 1.0),
        Param("MC_YAWRATE_P", 0.2, r, 0.0, 0.6),
        Param("MC_YAWRATE_I", 0.1, r, 0.0, 10.0),
        Param("MC_YAWRATE_D", 0.0, r, 0.0, 0.01),
        Param("MC_YAWRATE_K", 1.0, r, 0.0, 5.0),
        Param("MC_YR_INT_LIM", 0.3, r, 0.0, 1.0),
        Param("BAT_LOW_THR", 0.15, r, 0.12, 0.5),
        Param("BAT_CRIT_THR", 0.07, r, 0.05, 0.5),
        Param("BAT_EMERGEN_THR", 0.05, r, 0.03, 0.5),
        Param("MAV_SYS_ID", 1, i, 1, 250),
        Param("MAV_TYPE", 2, i, 0, 30),
        Param("SYS_AUTOSTART", 4001, i, 0, 9999999),
    ]


def rotor_params(ca: dict[str, float]) -> list[Param]:
    """CA_ROTOR_COUNT (INT32) and CA_ROTORn_PX/PY/PZ/KM/CT (REAL32), from ``model.allocation.rotor_params``."""
    out = []
    for name, value in ca.items():
        if name == "CA_ROTOR_COUNT":
            out.append(Param(name, value, INT32, 0, 12))
        else:
            out.append(Param(name, value, REAL32))
    return out


def sih_params(sih: dict[str, float]) -> list[Param]:
    """SIH_* (REAL32) as served by SIH SITL (``QuadXParams.sih_params``)."""
    return [Param(name, value, REAL32, 0.0) for name, value in sih.items()]
