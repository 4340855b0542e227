"""ROS-free physics core (numpy/scipy/numba only; no rclpy, no matplotlib): parameters, models,
integrators, the full vehicle as an object (:mod:`.vehicle`), stability, the error tree (:mod:`.errors`)."""
