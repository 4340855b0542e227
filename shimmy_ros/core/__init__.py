"""ROS-free physics core (numpy/scipy/numba only): parameters, models, integrators, stability."""
