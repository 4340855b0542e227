"""Thin rclpy nodes of the shimmy_ros suite (the work is done in the ROS-free packages).

Importing this package in a node process (``python -m shimmy_ros.nodes.<node>`` or a node's
console script) installs the SIGINT/SIGTERM handlers of :mod:`shimmy_ros.nodes.lifecycle` before
anything heavy (rclpy, numba, the node module) is imported; in any other process it does nothing.
"""

from shimmy_ros.nodes import lifecycle as _lifecycle

_lifecycle.install_early()
