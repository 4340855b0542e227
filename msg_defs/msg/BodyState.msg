# Planar state of the vehicle body (paper Eq. 28-29). SI units.
# header.stamp is the simulation time of the state; header.frame_id is the world frame
# (chassis_sim's world_frame, default "world"); v_x, v_y are body-frame velocities.
std_msgs/Header header

# status: validity of the state (shimmy_ros.core.validity; the limits are in docs/nodes.md)
uint8 STATUS_VALID = 0       # inside the model's range of validity, laterally stable
uint8 STATUS_NEAR_LIMIT = 1  # near the tyres' friction limit (slip >= 80 % of the Magic Formula peak, ...)
uint8 STATUS_SLIDING = 2     # lateral stability lost: slip past the Magic Formula peak or sideslip growing
uint8 STATUS_INVALID = 3     # outside the model's range of validity (small-angle slip/sideslip)

float64 v_x                # longitudinal speed u (constant in the model) [m/s]
float64 v_y                # lateral speed at the centre of gravity, body frame [m/s]
float64 yaw_rate           # omega_z [rad/s]
float64 x                  # X: position in the world frame [m]
float64 y                  # Y: position in the world frame [m]
float64 heading            # psi: yaw angle, wrapped to (-pi, pi] [rad]
float64 heading_unwrapped  # psi as integrated (continuous, not wrapped) [rad]
uint8 status               # STATUS_*
