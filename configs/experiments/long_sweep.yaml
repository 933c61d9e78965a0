# Longitudinal identification (thesis section 3.1): a long quadratic sweep added to the pitch
# output while the NDI loops hold hover (closed-loop injection: the axis is unstable open loop).
# Frequency-domain output error on (u, q, theta) gives X_u X_q X_d M_u M_q M_d.
name: long_sweep
description: Pitch-channel quadratic sweep 0.5-15 Hz for the longitudinal model
axis: longitudinal
channel: pitch
injection: output
trim: hover_hold
signal:
  type: quadratic_sweep     # f(t) = f0 + (f1 - f0) (t/T)^2: longest dwell at low frequency
  f_start_hz: 0.5
  f_end_hz: 15.0
  duration_s: 80.0          # T, fades included
  fade_in_s: 3.0
  fade_out_s: 2.0
amplitude:
  rates: 0.6                # rad/s added to the pitch-rate setpoint
  torque: 0.015             # normalized pitch torque (M_d * 0.015 = 8.6 rad/s^2)
settle_s: 4.0
recover_s: 4.0
limits:                     # overrides of configs/default.yaml safety: for this experiment only
  tilt_soft_deg: 20.0
  speed_soft_m_s: 2.0
