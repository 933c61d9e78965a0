# Tracking test (thesis section 4.3, Figure 10): a 30 deg doublet on the yaw angle, as an offset
# from the trim yaw captured at engage.
name: yaw_doublet
description: 30 deg doublet on the yaw-angle reference (3 s each way)
axis: directional
channel: yaw_angle
injection: reference
trim: hover_hold
signal:
  type: doublet
  pulse_s: 3.0
amplitude_deg: 30.0         # +30 deg for 3 s, then -30 deg for 3 s
settle_s: 3.0
recover_s: 6.0
limits:
  speed_soft_m_s: 1.5
