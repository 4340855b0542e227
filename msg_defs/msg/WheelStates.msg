# Steering states of the four independently steered wheels of the chassis.
# Wheel order in every array of this package: 0 = FL (front left), 1 = FR (front right),
# 2 = RL (rear left), 3 = RR (rear right). SI units throughout.
# header.stamp is the simulation time of the state.
std_msgs/Header header

float64[4] steer_angle       # theta: wheel-frame rotation about the kingpin [rad]
float64[4] steer_rate        # theta': its rate [rad/s]
float64[4] slip_angle        # alpha: tyre side-slip (stretched-string leading-point) angle [rad]
float64[4] lateral_force     # F_y = -Fmf(alpha): lateral tyre force on the body [N]
float64[4] steer_reference   # delta_ref: steer-by-wire reference angle in force [rad]
