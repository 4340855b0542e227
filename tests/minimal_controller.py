"""A minimal external steer-by-wire controller: publishes a constant SteeringCommand.

    python tests/minimal_controller.py --reference 0.02 0.02 0 0 --rate 100

It is what replaces the project's steer_by_wire node: a publisher of shimmy_msgs/SteeringCommand
on /steering/command (reliable, keep-last 10), references in rad, wheel order FL, FR, RL, RR.

    python tests/minimal_controller.py --reference 0.02 0.02 0 0 --lockstep

answers every /chassis/body_state instead (the command stamped with the state's stamp) and is a
lock-step follower: after each command it publishes shimmy_msgs/StepAck on ~/step_ack
(shimmy_ros.nodes.lockstep.FollowerAck), so chassis_sim in lock-step fast mode waits for it.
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
    ap.add_argument("--lockstep", action="store_true",
                    help="answer every body state (stamped with its stamp) and acknowledge it on ~/step_ack")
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

    if args.lockstep:
        from shimmy_msgs.msg import BodyState

        from shimmy_ros.nodes.lockstep import FollowerAck

        ack = FollowerAck(node)

        def answer(state: BodyState) -> None:
            msg.header.stamp = state.header.stamp
            pub.publish(msg)
            ack.handled_stamp(state.header.stamp, commanded=True)

        node.create_subscription(BodyState, "/chassis/body_state", answer,
                                 QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
    else:
        node.create_timer(1.0 / args.rate, tick)
    node.get_logger().info(f"publishing {args.reference} rad on /steering/command "
                           + ("on every body state (lock-step follower)" if args.lockstep else f"at {args.rate:g} Hz"))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
