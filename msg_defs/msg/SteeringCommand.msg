# Steer-by-wire reference for the four wheel actuators. Wheel order: FL, FR, RL, RR.
# header.stamp: time the command was computed (sim time when use_sim_time).
# The chassis treats a command older than its `command_timeout` parameter as stale.
std_msgs/Header header

float64[4] steer_reference   # delta_ref: reference steer angle of each wheel [rad]
