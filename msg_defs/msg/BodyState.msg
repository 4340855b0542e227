# Planar state of the vehicle body (paper Eq. 28-29). SI units.
# header.stamp is the simulation time; header.frame_id is the world frame.
std_msgs/Header header

float64 v_x        # longitudinal speed u (constant in the model) [m/s]
float64 v_y        # lateral speed at the centre of gravity, body frame [m/s]
float64 yaw_rate   # omega_z [rad/s]
float64 x          # X: position in the world frame [m]
float64 y          # Y: position in the world frame [m]
float64 heading    # psi: yaw angle [rad]
