# antx-offboard default configuration. Every field, its range and unit: antx_offboard/config.py.
# SI units; degrees only in fields named *_deg / *_deg_s.

controller:
  law: ndi                 # ndi (thesis inversion) | baseline (PX4-like cascade, needs no model)
  rates_stage: inversion   # inversion (of the model's rate_loop) | auto (only where needed) | ideal (assumed ideal)
  output: rates            # rates (SET_ATTITUDE_TARGET body rates + thrust) | torque (SET_ACTUATOR_CONTROL_TARGET)
  rate_hz: 250             # control loop rate [Hz]
  gains:                   # thesis Table 5
    roll:     {kp: 136.0, ki: 200.0, kd: 20.0}
    pitch:    {kp: 136.0, ki: 200.0, kd: 20.0}
    u:        {kp: 1.8, ki: 1.0}
    v:        {kp: 1.8, ki: 1.0}
    w:        {kp: 1.8, ki: 1.0}
    yaw_rate: {kp: 45.0, ki: 625.0}
    yaw:      {kp: 2.5}    # yaw angle -> yaw rate command [1/s] (not tabulated in the thesis)
    position: {kp: 0.4}    # position hold -> velocity command [1/s] outside the excitation
  filters:
    velocity_tau_s: 0.35   # first-order filter on u, v, w commands [s]
    attitude_wn_rad_s: 12.0
    attitude_zeta: 1.0
    yaw_wn_rad_s: 4.0
    yaw_zeta: 1.0
  limits:
    max_tilt_deg: 25.0
    max_rate_deg_s: 220.0
    max_yaw_rate_deg_s: 120.0
    thrust_min: 0.08
    thrust_max: 0.90
    max_velocity_m_s: 2.0
    max_vertical_velocity_m_s: 1.5
    max_torque: 1.0
  baseline:                # PX4 defaults; the vehicle's own MPC_*/MC_* parameters override them
    xy_p: 0.95             # MPC_XY_P [1/s]
    z_p: 1.0               # MPC_Z_P [1/s]
    xy_vel_p: 1.8          # MPC_XY_VEL_P_ACC [1/s]
    xy_vel_i: 0.4          # MPC_XY_VEL_I_ACC [1/s^2]
    xy_vel_d: 0.2          # MPC_XY_VEL_D_ACC
    z_vel_p: 4.0           # MPC_Z_VEL_P_ACC [1/s]
    z_vel_i: 2.0           # MPC_Z_VEL_I_ACC [1/s^2]
    z_vel_d: 0.0           # MPC_Z_VEL_D_ACC
    vel_deriv_lp_hz: 5.0   # MPC_VELD_LP [Hz]
    tilt_max_deg: 45.0     # MPC_TILTMAX_AIR (capped by limits.max_tilt_deg)
    roll_p: 6.5            # MC_ROLL_P [1/s]
    pitch_p: 6.5           # MC_PITCH_P [1/s]
    yaw_p: 2.8             # MC_YAW_P [1/s]
    yaw_weight: 0.4        # MC_YAW_WEIGHT
    roll_rate_max_deg_s: 220.0   # MC_ROLLRATE_MAX (capped by limits.max_rate_deg_s)
    pitch_rate_max_deg_s: 220.0  # MC_PITCHRATE_MAX
    yaw_rate_max_deg_s: 200.0    # MC_YAWRATE_MAX (capped by limits.max_yaw_rate_deg_s)

vehicle:
  hover_thrust: auto       # auto: read MPC_THR_HOVER from the vehicle; model: g/|Z_d|; or a number
  takeoff_altitude_m: 2.5

safety:                    # soft: abort excitation, hold under the baseline law; hard: hand back to PX4 hold
  tilt_soft_deg: 30.0
  tilt_hard_deg: 45.0
  rate_soft_deg_s: 250.0
  rate_hard_deg_s: 400.0
  speed_soft_m_s: 3.0
  speed_hard_m_s: 5.0
  geofence_xy_m: 15.0      # half-width of the box around the engage point
  altitude_min_m: 0.7      # above the engage-point ground
  altitude_max_m: 20.0
  battery_warn_pct: 30.0
  battery_land_pct: 15.0
  telemetry_timeout_s: 0.3
  experiment_timeout_margin_s: 10.0

guard:                     # loss of control: hand back to PX4 at once (outcome unstable)
  enabled: true
  window_s: 0.4            # sliding window of every detector [s]
  saturation_fraction: 0.1 # roll/pitch rate (or torque) setpoint at its limit this fraction of the window
  band_hz: [1.0, 8.0]      # oscillation band of the band-pass [Hz]
  attitude_oscillation_deg: 4.0   # RMS of the band-passed roll/pitch error (commanded - measured) [deg]
  rate_oscillation_deg_s: 60.0    # RMS of the band-passed roll/pitch rate [deg/s]
  rate_error_oscillation_deg_s: 100.0 # RMS of the band-passed rate setpoint minus rate (rates stage) [deg/s]
  tracking_error_deg: 15.0 # roll/pitch error beyond this for the whole window [deg]
  arm_delay_s: 0.2         # detectors start this long after a law takes over [s]
  min_swings: 3            # an oscillation: this many half-cycles above half the limit amplitude...
  swing_window_s: 0.8      # ...within this window [s] (a setpoint step's burst is not one)
  excitation_factor: 2.5   # oscillation limits x this while a sweep/PRBS moves the vehicle on purpose

link:
  connect: ""              # empty: start the bundled emulator; e.g. udpin://0.0.0.0:14540
  sysid: 1
  compid: 191
  target_sysid: 1
  target_compid: 1
  command_timeout_s: 1.0
  command_retries: 3
  heartbeat_timeout_s: 10.0
  signing_key: ""          # MAVLink 2 signing key file (64 hex chars, chmod 600); empty: no signing
  signing_link_id: 0       # our link id in the signatures
  require_signed: true     # with a key: refuse unsigned vehicle messages

runtime:
  engage_stream_s: 0.6
  mode_confirm_timeout_s: 3.0
  landed_timeout_s: 60.0
  lockstep_timeout_s: 5.0
  lockstep_free_run_speed: 10.0   # bundled lockstep emulator: x real time while PX4 flies (ground, landing)

log:
  dir: logs
  flush_interval_s: 0.5
  chunk_size: 262144
  raw_mavlink: true
  queue_size: 100000
  keep_max_mb: 2048         # serve: delete the oldest logs beyond this total [MB] (0: no limit)
  keep_days: 30             # serve: delete logs older than this [days] (0: keep)
