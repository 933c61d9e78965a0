# Directional identification (thesis section 3.3): PRBS on the yaw output; time-domain output
# error on r gives N_r N_d. 511 bits of 50 ms: 25.55 s period, flat to 8 Hz (N_r pole ~2.9 Hz).
name: dir_prbs
description: Yaw-channel PRBS (order 9, 50 ms bits, 2 periods) for the directional model
axis: directional
channel: yaw
injection: output
trim: hover_hold
signal:
  type: prbs
  order: 9                  # 2^9 - 1 = 511 bits per period
  bit_s: 0.05
  periods: 2
amplitude:
  rates: 0.8                # rad/s added to the yaw-rate setpoint
  torque: 0.04              # normalized yaw torque (N_d * 0.04 = 10.3 rad/s^2)
settle_s: 4.0
recover_s: 4.0
limits:
  tilt_soft_deg: 20.0
