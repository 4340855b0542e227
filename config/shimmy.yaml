# shimmy_ros parameters, in the ROS 2 params-file form (`--ros-args --params-file config/shimmy.yaml`).
# The `shimmy` command line reads the same file (`--config config/shimmy.yaml`); it takes the model
# keys (wheel.*, tyre.*, nes.*, vehicle.*, simulation.*) from the chassis_sim section.
# SI units throughout; ranges are checked (see README, 'Parameters'). Wheel order: FL, FR, RL, RR.
# Defaults: Table 1 of the paper; tyre.mu from `shimmy calibrate` (least-squares fit of the paper's
# Hopf speeds 14/33 m/s with tyre.F_z = static front load).
chassis_sim:
  ros__parameters:
    # --- node settings of chassis_sim (not model keys; see docs/nodes.md) ---------------------
    mode: "realtime"  # 'realtime' (paced to the wall clock) or 'fast' (as fast as possible)
    publish_rate: 200.0  # state topics, simulation time; rounded to whole RK4 steps [Hz]
    pose_rate: 50.0  # /chassis/pose, /chassis/twist, /tf: every round(publish_rate / pose_rate)-th state [Hz]
    clock_rate: 200.0  # /clock, simulation time, at most publish_rate [Hz]
    max_real_time_factor: 0.0  # fast mode: cap on simulated/wall time, 0 = no cap
    command_timeout: 0.5  # steering command stale after this much simulation time since reception [s]
    steer_limit: 0.35  # |steer_reference| above this is refused [rad]
    stale_ramp_rate: 0.2  # stale reference ramps to 0 at this rate [rad/s]
    diagnostics_period: 1.0  # /diagnostics period, wall clock [s]
    duration: 0.0  # stop after this much simulation time, 0 = run until stopped [s]
    wait_for_subscribers: 0  # start integrating once this many nodes subscribe to the state topics
    wait_timeout: 10.0  # longest such wait, wall clock; then start anyway [s]
    world_frame: "world"  # frame_id of pose and body_state
    body_frame: "base_link"  # frame_id of twist, wheel and NES states
    validity_policy: "continue"  # on SLIDING/INVALID state: 'continue' (report), 'hold' (freeze until ~/reset), 'reset_after'
    validity_reset_delay: 2.0  # reset_after: simulation time in SLIDING/INVALID before the reset [s]
    # --- model (shimmy_ros.core.params.SCHEMA) -------------------------------------------------
    wheel:
      m_w: 30.0  # unsprung wheel mass m_w [kg]
      J_wz: 6.0  # wheel inertia about its axis z, J_w,z [kg m^2]
      J_wy: 1.5  # wheel spin inertia J_w,y (gyroscopic term) [kg m^2]
      C_w: 36.0  # kingpin (steer actuator) rotational damping C_w [N m s/rad]
      K_w: 8820.0  # kingpin (steer actuator) rotational stiffness K_w [N m/rad]
      K_t: 40000.0  # tyre vertical stiffness K_t (term K_t R r gamma^2) [N/m]
      R: 0.36  # wheel radius R [m]
      r: 0.06  # lateral offset wheel centre to kingpin r [m]
      gamma: 0.04  # kingpin inclination gamma [rad]
    tyre:
      sigma: 0.6  # relaxation length sigma (stretched string) [m]
      a: 0.2  # half contact length a [m]
      e: 0.1  # pneumatic trail e [m]
      B: 13.0  # Magic Formula stiffness factor B (Eq. 7) [1/rad]
      C: 1.2  # Magic Formula shape factor C (Eq. 7)
      E: -1.0  # Magic Formula curvature factor E (Eq. 7)
      mu: 0.503941  # tyre-road friction coefficient mu (calibrated, see `shimmy calibrate`)
      F_z: 3232.044642857143  # vertical load of the single-wheel system F_z (default: static front load) [N]
      moment_arm: "e"  # lever of the lateral force about the kingpin: 'e' (Eq. 9) or 'e+R*gamma' (Eq. 1)
    nes:
      m_s: 1.0  # NES mass m_s [kg]
      l: 0.3  # NES arm length l [m]
      K_NES: 5.76e+08  # NES cubic stiffness K_NES (= m_s omega_s^2) [N/m^3]
      C_NES: 9.0  # NES linear damping C_NES (= m_s zeta_s) [N s/m]
      delta_k_s: 0.0  # linear stiffness uncertainty delta k_s (Eq. 25) [1/s^2]
      delta_zeta_s: 0.0  # linear damping uncertainty delta zeta_s (Eq. 25) [1/s]
      enabled: [true, true, true, true]  # NES active per wheel (FL, FR, RL, RR)
    vehicle:
      m_v: 1230.0  # vehicle mass m_v [kg]
      J_v: 2150.0  # vehicle yaw inertia J_v [kg m^2]
      l_f: 1.3  # centre of gravity to front axle l_f [m]
      l_r: 1.5  # centre of gravity to rear axle l_r [m]
      d_T: 0.74  # half track d_T (left/right contact speeds u -/+ d_T omega_z); 0 gives the printed Eq. 27 [m]
      g: 9.81  # gravity for the static wheel loads [m/s^2]
      wheel_loads: "static"  # per-wheel vertical load: 'static' (m_v g l_r / (2 L) front, m_v g l_f / (2 L) rear) or 'uniform' (tyre.F_z on each wheel)
    simulation:
      speed: 20.0  # longitudinal speed u = v_x [m/s]
      dt: 0.0005  # fixed RK4 step [s]
      initial_steer_angle: [0.001, 0.0, 0.0, 0.0]  # initial steer angle theta(0) per wheel (FL, FR, RL, RR); small values reach the low-amplitude NES branch, large ones (>~0.01) the high LCO [rad]
      divergence_limit: 1.5  # |theta| above which a run is declared diverged [rad]

shimmy_estimator:
  ros__parameters:
    publish_rate: 10.0  # /shimmy/estimate, in the time base of the wheel-state stamps [Hz]
    window: 2.0  # sliding window [s]
    warn_amplitude: 0.005  # WARN alarm at this mean |peak| steer angle [rad]
    shimmy_amplitude: 0.02  # SHIMMY alarm at this amplitude [rad]
    hysteresis: 0.8  # an alarm clears below this fraction of its threshold
    trend_threshold: 0.05  # |d ln(peak)/dt| below this: steady [1/s]
    frequency_min: 1.0  # plausible band of an oscillation: below (or < 2 cycles per window) = none [Hz]
    frequency_max: 30.0  # upper end of the plausible band [Hz]
    alarm_dwell: 1.0  # an alarm is lowered only after this long below its release level (data time) [s]
    diagnostics_period: 1.0  # wall clock [s]
    body_frame: "base_link"  # frame_id of /shimmy/estimate

steer_by_wire:
  ros__parameters:
    rate: 50.0  # command rate in the body-state time base [Hz]
    mode: "yaw_rate"  # 'yaw_rate' (follow /cmd_vel angular.z) or 'lane_keeping' (hold Y = 0)
    geometry:  # must match the chassis' vehicle.l_f, vehicle.l_r, vehicle.d_T
      l_f: 1.3  # [m]
      l_r: 1.5  # [m]
      d_T: 0.74  # [m]
    yaw_rate_gain: 0.05  # yaw-rate feedback k_r [rad/(rad/s)]
    feedforward_gain: 1.0  # scale of the kinematic feedforward L r_d / u
    understeer_gradient: 0.0  # K_us [rad/(m/s^2)]; 0: neutral steer (the default model)
    rear_ratio: 0.0  # rear/front steer ratio; negative counter-steers; 0: rear wheels straight
    ackermann: true  # split each axle's angle to left/right by Ackermann geometry
    max_steer: 0.2  # clamp of every wheel reference (<= chassis_sim steer_limit) [rad]
    max_yaw_rate: 0.5  # clamp of the yaw-rate demand [rad/s]
    friction:  # friction limit of the demand: u |r_d| <= fraction * mu * g
      mu: 0.503941  # must match the chassis' tyre.mu (times the Magic Formula peak factor, 1 here)
      fraction: 0.8  # share of mu g the demanded lateral acceleration may use
    min_speed: 1.0  # the law uses at least this speed [m/s]
    lane:
      lookahead_time: 1.0  # look-ahead time T_la [s]
      heading_gain: 2.0  # heading gain k_psi [1/s]
    filter:
      enabled: true  # low-pass the references below the shimmy band
      cutoff_ratio: 0.25  # cut-off = ratio x estimated shimmy frequency
      cutoff_min: 0.2  # [Hz]
      cutoff_max: 3.0  # [Hz]
      nominal_frequency: 6.0  # shimmy frequency assumed without a credible estimate [Hz]
      min_amplitude: 0.0005  # smallest estimated amplitude whose frequency is trusted [rad]
    alarm:
      warn_feedback_scale: 0.5  # feedback gain factor on a wheel in WARN
      shimmy_feedback_scale: 0.0  # feedback gain factor on a wheel in SHIMMY (feedforward only)
    cmd_vel_timeout: 1.0  # /cmd_vel older than this (body-state time) = zero demand [s]
    estimate_timeout: 1.0  # /shimmy/estimate older than this is ignored [s]
    diagnostics_period: 1.0  # wall clock [s]
    body_frame: "base_link"  # frame_id of /steering/command
