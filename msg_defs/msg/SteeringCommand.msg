# Steer-by-wire reference for the four wheel actuators. Wheel order: FL, FR, RL, RR.
# header.stamp: simulation time of the body state the command answers (steer_by_wire stamps it
# with that body-state stamp; an external controller should do the same). chassis_sim measures a
# command's age from its reception, in simulation time, and treats a command older than its
# `command_timeout` parameter as stale; in lock-step fast mode it matches a command to the state
# it answers by this stamp.
# header.frame_id: the body frame ("base_link"): the references are steer angles about each kingpin.
std_msgs/Header header

float64[4] steer_reference   # delta_ref: reference steer angle of each wheel [rad]
