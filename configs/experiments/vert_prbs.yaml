# Vertical identification (thesis section 3.3): PRBS on the thrust around hover; time-domain
# output error on w gives Z_w Z_d. 255 bits of 100 ms: 25.5 s period, flat to 4 Hz.
name: vert_prbs
description: Thrust PRBS (order 8, 100 ms bits, 2 periods) for the vertical model
axis: vertical
channel: thrust
injection: output
trim: hover_hold
signal:
  type: prbs
  order: 8                  # 2^8 - 1 = 255 bits per period
  bit_s: 0.1
  periods: 2
amplitude: 0.04             # normalized thrust, both output stages (Z_d * 0.04 = 0.95 m/s^2)
settle_s: 4.0
recover_s: 4.0
limits:
  tilt_soft_deg: 20.0
