"""shimmy_ros: wheel shimmy of a by-wire chassis and its suppression by nonlinear energy sinks.

``shimmy_ros.core`` is the ROS-free physics core; ``shimmy_ros.nodes`` holds the thin rclpy nodes.
"""

__version__ = "0.1.0"
