# Lateral identification (thesis section 3.2): the same quadratic sweep on the roll output,
# closed loop. Frequency-domain output error on (v, p, phi) gives Y_v Y_d L_v L_p L_d (Y_p = 0).
name: lat_sweep
description: Roll-channel quadratic sweep 0.5-15 Hz for the lateral model
axis: lateral
channel: roll
injection: output
trim: hover_hold
signal:
  type: quadratic_sweep
  f_start_hz: 0.5
  f_end_hz: 15.0
  duration_s: 80.0
  fade_in_s: 3.0
  fade_out_s: 2.0
amplitude:
  rates: 0.6                # rad/s added to the roll-rate setpoint
  torque: 0.015             # normalized roll torque (L_d * 0.015 = 10.3 rad/s^2)
settle_s: 4.0
recover_s: 4.0
limits:
  tilt_soft_deg: 20.0
  speed_soft_m_s: 2.0
