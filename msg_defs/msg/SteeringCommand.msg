# Steer-by-wire reference for the four wheel actuators. Wheel order: FL, FR, RL, RR.
# header.stamp: simulation time the command was computed for (steer_by_wire stamps it with the
# body-state time it reacted to; an external controller should do the same). chassis_sim does
# not use the stamp: it measures a command's age from its reception, in simulation time, and
# treats a command older than its `command_timeout` parameter as stale.
# header.frame_id: the body frame ("base_link"): the references are steer angles about each kingpin.
std_msgs/Header header

float64[4] steer_reference   # delta_ref: reference steer angle of each wheel [rad]
