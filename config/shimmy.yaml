# shimmy_ros parameters, in the ROS 2 params-file form (`--ros-args --params-file config/shimmy.yaml`).
# The `shimmy` command line reads the same file (`--config config/shimmy.yaml`); it takes the model
# keys (wheel.*, tyre.*, nes.*, vehicle.*, simulation.*) from the chassis_sim section.
# SI units throughout; ranges are checked (see README, 'Parameters'). Wheel order: FL, FR, RL, RR.
# Defaults: Table 1 of the paper; tyre.mu from `shimmy calibrate` (least-squares fit of the paper's
# Hopf speeds 14/33 m/s with tyre.F_z = static front load).
chassis_sim:
  ros__parameters:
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
