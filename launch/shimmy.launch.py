"""Bring up the shimmy_ros suite on a full ROS 2 install (Jazzy/Kilted).

    ros2 launch shimmy_ros shimmy.launch.py
    ros2 launch shimmy_ros shimmy.launch.py use_sim_time:=true params_file:=/path/to/my.yaml

Starts chassis_sim, shimmy_estimator, steer_by_wire and recorder, each with the installed
share/shimmy_ros/config/shimmy.yaml (or `params_file`). Node names are the nodes' own; the
sections of the params file are keyed by them.

use_sim_time is given to the nodes that follow the simulation clock (estimator, steer-by-wire,
recorder). chassis_sim is the source of the simulation time (/clock), so it is not told to wait
for a clock of its own.

launch/launch_ros are not available from pip: on a pip-only machine use `shimmy bringup`
(shimmy_ros.bringup) instead.
"""

# ruff: noqa: I001  (ruff takes the repository's launch/ folder for the first-party package `launch`)
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = "shimmy_ros"
CLOCK_SOURCE = "chassis_sim"
FOLLOWERS = ("shimmy_estimator", "steer_by_wire", "recorder")


def generate_launch_description() -> LaunchDescription:
    use_sim_time = LaunchConfiguration("use_sim_time")
    params_file = LaunchConfiguration("params_file")

    arguments = [
        DeclareLaunchArgument(
            "use_sim_time",
            default_value="false",
            choices=["true", "false"],
            description="Estimator, steer-by-wire and recorder follow /clock from chassis_sim",
        ),
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), "config", "shimmy.yaml"]),
            description="ROS 2 params file for all nodes (default: the installed config/shimmy.yaml)",
        ),
    ]

    sim_time = {"use_sim_time": ParameterValue(use_sim_time, value_type=bool)}
    nodes = [
        Node(
            package=PACKAGE,
            executable=CLOCK_SOURCE,
            parameters=[params_file],
            output="screen",
            emulate_tty=True,
        )
    ]
    nodes += [
        Node(
            package=PACKAGE,
            executable=executable,
            parameters=[params_file, sim_time],
            output="screen",
            emulate_tty=True,
        )
        for executable in FOLLOWERS
    ]
    return LaunchDescription(arguments + nodes)
