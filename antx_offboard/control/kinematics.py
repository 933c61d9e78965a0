"""Attitude kinematics and the per-axis model inversions of the NDI law (thesis eqs. 5-6).

ZYX Euler angles (phi, theta, psi), FRD body rates (p, q, r)::

    p = phi' - sin(theta) psi'
    q = cos(phi) theta' + sin(phi) cos(theta) psi'
    r = -sin(phi) theta' + cos(phi) cos(theta) psi'

The roll and pitch channels command Euler-angle accelerations (or rates), the yaw channel a body
yaw acceleration (or rate), as in the thesis (attitude PID, yaw-rate PI). The functions below
solve the mixed sets for the body quantities. Plain floats: these run in the control tick.
"""

from __future__ import annotations

import math

__all__ = [
    "body_rates_to_euler_rates",
    "euler_accel_to_body",
    "euler_rates_to_body",
    "invert_rates_dynamics",
    "invert_thrust",
]

#: |cos(theta)| floor for the kinematic divisions (theta = +-90 deg is outside any tilt limit).
COS_MIN = 1e-3


def _cos_floor(c: float) -> float:
    if -COS_MIN < c < COS_MIN:
        return COS_MIN if c >= 0.0 else -COS_MIN
    return c


def body_rates_to_euler_rates(
    phi: float, theta: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """(phi', theta', psi') [rad/s] from body rates [rad/s]."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    cth = _cos_floor(math.cos(theta))
    a = sphi * q + cphi * r
    return p + a * math.sin(theta) / cth, cphi * q - sphi * r, a / cth


def euler_rates_to_body(
    phi: float, theta: float, phi_dot: float, theta_dot: float, psi_dot: float
) -> tuple[float, float, float]:
    """Body rates (p, q, r) [rad/s] of Euler rates (phi', theta', psi') at (phi, theta)."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (
        phi_dot - sth * psi_dot,
        cphi * theta_dot + sphi * cth * psi_dot,
        -sphi * theta_dot + cphi * cth * psi_dot,
    )


def euler_accel_to_body(
    phi: float,
    theta: float,
    phi_dot: float,
    theta_dot: float,
    psi_dot: float,
    phi_ddot: float,
    theta_ddot: float,
    r_dot: float,
) -> tuple[float, float, float]:
    """Body angular accelerations (p', q', r') that give Euler accelerations (phi'', theta'')
    with body yaw acceleration ``r_dot``, at Euler angles/rates (phi, theta, phi', theta', psi').

    Time derivative of the rate relation above, yaw row solved for psi''.
    """
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    psi_ddot = (
        r_dot
        + cphi * phi_dot * theta_dot
        + sphi * theta_ddot
        + sphi * cth * phi_dot * psi_dot
        + cphi * sth * theta_dot * psi_dot
    ) / _cos_floor(cphi * cth)
    p_dot = phi_ddot - cth * theta_dot * psi_dot - sth * psi_ddot
    q_dot = (
        -sphi * phi_dot * theta_dot
        + cphi * theta_ddot
        + cphi * cth * phi_dot * psi_dot
        - sphi * sth * theta_dot * psi_dot
        + sphi * cth * psi_ddot
    )
    return p_dot, q_dot, r_dot


def invert_rates_dynamics(
    c: tuple[float, ...],
    nu_p: float,
    nu_q: float,
    nu_r: float,
    u: float,
    v: float,
    p: float,
    q: float,
    r: float,
) -> tuple[float, float, float]:
    """Normalized torques (d_roll, d_pitch, d_yaw) = (CB)^-1 (nu - CA x) for y = (p, q, r).

    Thesis models (Tables 1-3): p' = L_v v + L_p p + L_d d_roll, q' = M_u u + M_q q + M_d d_pitch,
    r' = N_r r + N_d d_yaw. ``c`` = (L_v, L_p, L_d, M_u, M_q, M_d, N_r, N_d).
    """
    Lv, Lp, Ld, Mu, Mq, Md, Nr, Nd = c
    return (nu_p - Lv * v - Lp * p) / Ld, (nu_q - Mu * u - Mq * q) / Md, (nu_r - Nr * r) / Nd


def invert_thrust(
    hover_thrust: float, Z_w: float, Z_d: float, nu_w: float, w: float, phi: float, theta: float
) -> float:
    """Absolute normalized thrust for body w' = nu_w.

    Plant (sim, exact gravity projection): w' = Z_w w + Z_d T + g cos(phi) cos(theta); with the
    trim Z_d T_hover = -g: T = T_hover cos(phi) cos(theta) + (nu_w - Z_w w) / Z_d.
    """
    return hover_thrust * math.cos(phi) * math.cos(theta) + (nu_w - Z_w * w) / Z_d
