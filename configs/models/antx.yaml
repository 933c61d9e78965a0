# ANT-X quadrotor grey-box model, identified around hover.
# Source: thesis "Multicopter UAV control via dynamic inversion" (PoliMi 2023-24), Tables 1-4.
# value in SI units, sigma_pct = standard deviation of the estimate in percent of the value.
# Inputs delta_* are deviations from trim in the normalized torque/thrust units of PX4's mixer.
name: antx
source: "thesis Tables 1-4 (ANT-X, FlyART, Politecnico di Milano)"
longitudinal:            # x = [u, q, theta], u = delta_long   (Table 1, frequency domain)
  X_u: {value: -0.1015,   unit: 1/s,          sigma_pct: 21.448}
  X_q: {value: -0.043954, unit: m/(s rad),    sigma_pct: 18.86}
  X_d: {value: 6.8626,    unit: m/s^2,        sigma_pct: 5.7967}
  M_u: {value: 3.191,     unit: rad/(s m),    sigma_pct: 7.8898}
  M_q: {value: 0.72024,   unit: 1/s,          sigma_pct: 13.919}
  M_d: {value: 574.61,    unit: rad/s^2,      sigma_pct: 0.99916}
lateral:                 # x = [v, p, phi], u = delta_lat      (Table 2, frequency domain)
  Y_v: {value: -0.27567,  unit: 1/s,          sigma_pct: 15.543}
  Y_p: {value: 0.0,       unit: m/(s rad),    sigma_pct: 90.737}   # identified 0.01639, excluded (sigma 90 %)
  Y_d: {value: -2.645,    unit: m/s^2,        sigma_pct: 16.391}
  L_v: {value: 3.7846,    unit: rad/(s m),    sigma_pct: 9.1561}
  L_p: {value: 1.1364,    unit: 1/s,          sigma_pct: 10.333}
  L_d: {value: 686.6,     unit: rad/s^2,      sigma_pct: 0.81786}
directional:             # x = [r, psi], u = delta_dir         (Table 3, time domain, PRBS)
  N_r: {value: -17.981,   unit: 1/s,          sigma_pct: 3.1124}
  N_d: {value: 257.06,    unit: rad/s^2,      sigma_pct: 1.7156}
vertical:                # x = [w], u = delta_vert (w positive down)  (Table 4, time domain, PRBS)
  Z_w: {value: -0.615141, unit: 1/s,          sigma_pct: 1.9633}
  Z_d: {value: -23.748,   unit: m/s^2,        sigma_pct: 0.3948}
# PX4's closed rate loop on the ANT-X emulator (sim.Plant, its default PX4 rate loop, gains
# below), first order + delay fitted to a 0.3 rad/s rate step at hover by bench/fit_rate_loop.py.
# Not identified in the thesis; sigma_pct nominal. Yaw is poorly described by a unity-gain first
# order: the strong N_r damping leaves a P-only DC gain of 0.74 that the integrator closes slowly.
rate_loop:
  roll:                  # fit window 0.6 s, rms error 5.4 % of the step
    tau_s:   {value: 0.0201, unit: s, sigma_pct: 10}
    delay_s: {value: 0.0069, unit: s, sigma_pct: 20}
  pitch:                 # fit window 0.6 s, rms error 3.2 % of the step
    tau_s:   {value: 0.0216, unit: s, sigma_pct: 10}
    delay_s: {value: 0.0076, unit: s, sigma_pct: 20}
  yaw:                   # fit window 1.5 s, rms error 18 % of the step
    tau_s:   {value: 0.0929, unit: s, sigma_pct: 10}
    delay_s: {value: 0.0, unit: s, sigma_pct: 20}
  gains: {MC_ROLLRATE_P: 0.15, MC_ROLLRATE_I: 0.2, MC_ROLLRATE_D: 0.003, MC_ROLLRATE_K: 1.0,
          MC_PITCHRATE_P: 0.15, MC_PITCHRATE_I: 0.2, MC_PITCHRATE_D: 0.003, MC_PITCHRATE_K: 1.0,
          MC_YAWRATE_P: 0.2, MC_YAWRATE_I: 0.1, MC_YAWRATE_D: 0.0, MC_YAWRATE_K: 1.0}
