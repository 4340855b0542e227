"""Thin rclpy nodes of the shimmy_ros suite (the work is done in the ROS-free packages)."""
