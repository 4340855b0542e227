# Lock-step acknowledgement of a follower of chassis_sim (docs/nodes.md, "Lock-step fast mode").
# Each follower publishes it on its own topic `~/step_ack` (e.g. /steer_by_wire/step_ack), reliable,
# automatic liveliness with a 1 s lease: chassis_sim subscribes to every topic of this type and
# takes a follower whose liveliness is lost as dead (it stops waiting for it).
# Published after the follower has completely handled the state stamped `stamp` (its outputs
# for that state, e.g. a steering command or an estimate, are published before the ack).
string follower                   # fully qualified node name of the follower
builtin_interfaces/Time stamp     # simulation time of the newest state handled
builtin_interfaces/Time grant     # chassis_sim may integrate from any t < grant without a newer ack
                                  # (the follower acks again the first state it gets at t >= grant)
bool commanded                    # a /steering/command stamped `stamp` was published before this ack
