# Nonlinear energy sink (NES) on each wheel (paper Eq. 17-18, 25). Wheel order: FL, FR, RL, RR.
# header.stamp is the simulation time of the state.
std_msgs/Header header

float64[4] stroke            # e_y = y - l*theta: NES mass displacement relative to the wheel frame [m]
float64[4] stroke_velocity   # e_y' [m/s]
float64[4] force             # F_NES = C_NES e_y' + K_NES e_y^3 (+ Eq. 25 terms), on the NES mass as -F [N]
bool[4] enabled              # false: the NES of that wheel is locked out (no force)
