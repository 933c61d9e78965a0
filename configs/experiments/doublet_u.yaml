# Tracking test (thesis section 4.3): a 0.5 m/s doublet on the forward velocity u reference,
# as flown on the ANT-X; the NDI loops track the first-order filtered command.
name: doublet_u
description: 0.5 m/s doublet on the forward velocity u reference (3 s each way)
axis: longitudinal
channel: u
injection: reference
trim: hover_hold
signal:
  type: doublet
  pulse_s: 3.0              # +A for 3 s, then -A for 3 s
amplitude: 0.5             # m/s on the body u reference (forward first)
settle_s: 3.0
recover_s: 6.0
limits:
  speed_soft_m_s: 1.5
