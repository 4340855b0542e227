"""A minimal external steer-by-wire controller: publishes a constant SteeringCommand.

    python tests/minimal_controller.py --reference 0.02 0.02 0 0 --rate 100

It is what replaces the project's steer_by_wire node: a publisher of shimmy_msgs/SteeringCommand
on /steering/command (reliable, keep-last 10), references in rad, wheel order FL, FR, RL, RR.
"""

from __future__ import annotations

import argparse

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from shimmy_msgs.msg import SteeringCommand


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", type=float, nargs=4, default=[0.0] * 4, metavar=("FL", "FR", "RL", "RR"))
    ap.add_argument("--rate", type=float, default=100.0, help="Hz (wall clock)")
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=ros_args)
    node = Node("minimal_controller")
    pub = node.create_publisher(SteeringCommand, "/steering/command",
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    msg = SteeringCommand()
    msg.steer_reference = np.array(args.reference, dtype=float)

    def tick() -> None:
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)

    node.create_timer(1.0 / args.rate, tick)
    node.get_logger().info(f"publishing {args.reference} rad on /steering/command at {args.rate:g} Hz")
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
