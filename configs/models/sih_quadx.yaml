# PX4 SIH's default quadrotor (airframe 10040_sihsim_quadx), derivatives COMPUTED from its physics
# (antx_offboard/sim/quadx.py, PX4 src/modules/simulation/simulator_sih/sih.cpp), not identified.
# Same axes, names and units as antx.yaml: inputs delta_* are PX4's normalized torque commands
# [-1, 1] and normalized collective thrust [0, 1], through PX4's control allocation.
#
# Physics: SIH_MASS m = 1.0 kg; SIH_IXX = SIH_IYY = 0.025, SIH_IZZ = 0.030 kg m^2; SIH_T_MAX
# T = 5.0 N per rotor at u = 1; SIH_Q_MAX Q = 0.1 N m per rotor at u = 1; SIH_L_ROLL =
# SIH_L_PITCH = l = 0.2 m; SIH_KDV = 1.0 N/(m/s); SIH_KDW = 0.025 N m/(rad/s); SIH_T_TAU 0.05 s.
# Allocation (PX4 pseudo-inverse of the CA_ROTOR* effectiveness, normalized): a roll or pitch
# command of 1 moves each motor by +-1/sqrt(2); yaw 1 moves each by +-1; thrust 1 puts every
# motor at 1. SIH: roll moment l T (-u0 + u1 + u2 - u3), pitch l T (u0 - u1 + u2 - u3), yaw
# Q (u0 + u1 - u2 - u3), thrust T (u0 + u1 + u2 + u3), drag -KDV v and -KDW omega.
#
#   L_d = 4 (1/sqrt 2) l T / IXX = 2.8284 N m / 0.025   = 113.137 rad/s^2 per unit roll
#   M_d = 4 (1/sqrt 2) l T / IYY = 2.8284 N m / 0.025   = 113.137 rad/s^2 per unit pitch
#   N_d = 4 Q / IZZ              = 0.4 N m / 0.030      =  13.333 rad/s^2 per unit yaw
#   Z_d = -4 T / m               = -20 N / 1 kg         = -20.0 m/s^2 per unit thrust
#         (hover thrust g/|Z_d| = 9.80665/20 = 0.4903; PX4's MPC_THR_HOVER default is 0.5)
#   X_u = Y_v = Z_w = -KDV / m   = -1.0 1/s (linear isotropic drag on the air-relative velocity)
#   L_p = M_q = -KDW / IXX       = -1.0 1/s;   N_r = -KDW / IZZ = -0.8333 1/s
#   X_q, X_d, M_u, Y_p, Y_d, L_v = 0: the rotors only push along body z, SIH has no
#         speed-dependent moment and no rotor drag term coupling velocity and attitude.
# sigma_pct 5 everywhere: the size of the emulator's --mismatch on mass, inertia and T_MAX.
name: sih_quadx
source: "computed from PX4 SIH physics (airframe 10040_sihsim_quadx), see comments"
longitudinal:            # x = [u, q, theta], u = delta_long
  X_u: {value: -1.0,      unit: 1/s,          sigma_pct: 5}
  X_q: {value: 0.0,       unit: m/(s rad),    sigma_pct: 5}
  X_d: {value: 0.0,       unit: m/s^2,        sigma_pct: 5}
  M_u: {value: 0.0,       unit: rad/(s m),    sigma_pct: 5}
  M_q: {value: -1.0,      unit: 1/s,          sigma_pct: 5}
  M_d: {value: 113.137,   unit: rad/s^2,      sigma_pct: 5}
lateral:                 # x = [v, p, phi], u = delta_lat
  Y_v: {value: -1.0,      unit: 1/s,          sigma_pct: 5}
  Y_p: {value: 0.0,       unit: m/(s rad),    sigma_pct: 5}
  Y_d: {value: 0.0,       unit: m/s^2,        sigma_pct: 5}
  L_v: {value: 0.0,       unit: rad/(s m),    sigma_pct: 5}
  L_p: {value: -1.0,      unit: 1/s,          sigma_pct: 5}
  L_d: {value: 113.137,   unit: rad/s^2,      sigma_pct: 5}
directional:             # x = [r, psi], u = delta_dir
  N_r: {value: -0.83333,  unit: 1/s,          sigma_pct: 5}
  N_d: {value: 13.3333,   unit: rad/s^2,      sigma_pct: 5}
vertical:                # x = [w], u = delta_vert (w positive down)
  Z_w: {value: -1.0,      unit: 1/s,          sigma_pct: 5}
  Z_d: {value: -20.0,     unit: m/s^2,        sigma_pct: 5}
# PX4's closed rate loop (PX4 default gains below) on this plant, first order + delay fitted to a
# 0.3 rad/s rate step at hover by bench/fit_rate_loop.py. sigma_pct: nominal (a fit on the
# emulator, not flight data). Roll/pitch overshoot 6 % (the 50 ms motors), which a first order
# cannot show; yaw has P-only DC gain 0.77 and rises the rest of the way on the integrator.
rate_loop:
  roll:                  # fit window 0.6 s, rms error 5.5 % of the step
    tau_s:   {value: 0.0510, unit: s, sigma_pct: 10}
    delay_s: {value: 0.0312, unit: s, sigma_pct: 20}
  pitch:                 # fit window 0.6 s, rms error 5.5 % of the step
    tau_s:   {value: 0.0510, unit: s, sigma_pct: 10}
    delay_s: {value: 0.0312, unit: s, sigma_pct: 20}
  yaw:                   # fit window 1.5 s, rms error 2.9 % of the step
    tau_s:   {value: 0.4331, unit: s, sigma_pct: 10}
    delay_s: {value: 0.0130, unit: s, sigma_pct: 20}
  gains: {MC_ROLLRATE_P: 0.15, MC_ROLLRATE_I: 0.2, MC_ROLLRATE_D: 0.003, MC_ROLLRATE_K: 1.0,
          MC_PITCHRATE_P: 0.15, MC_PITCHRATE_I: 0.2, MC_PITCHRATE_D: 0.003, MC_PITCHRATE_K: 1.0,
          MC_YAWRATE_P: 0.2, MC_YAWRATE_I: 0.1, MC_YAWRATE_D: 0.0, MC_YAWRATE_K: 1.0}
