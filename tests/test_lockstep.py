"""Lock-step logic (shimmy_ros/nodes/lockstep.py) without DDS: the follower's ack policy and the
simulation's barrier, driven together through a simulated exchange."""

from __future__ import annotations

import struct

from shimmy_ros.nodes.lockstep import EPS_NS, AckPolicy, Barrier, cdr_stamp_ns, to_ns

P = to_ns(0.005)  # publish period 200 Hz


def controller_next(t_ns: int, rate: float = 50.0) -> int:
    """steer_by_wire's next control instant after a command at t."""
    import math

    return to_ns((math.floor(t_ns * 1e-9 * rate + 1e-9) + 1) / rate)


def test_controller_acks_only_at_its_control_instants_and_the_barrier_waits_there() -> None:
    pol, bar = AckPolicy(), Barrier()
    bar.expect("/steer_by_wire/step_ack")
    assert [f.key for f in bar.waiting_for(0)] == ["/steer_by_wire/step_ack"]  # expected before any ack
    held = []
    for k in range(40):
        t = k * P
        commands_here = k % 4 == 0  # 50 Hz of 200 Hz states
        grant = pol.on_state(t, controller_next(t) if commands_here else None, output=commands_here)
        if commands_here:
            assert grant == controller_next(t)
            bar.command(t)  # the command (published before the ack) arrives
            bar.ack("/steer_by_wire/step_ack", "/steer_by_wire", t, grant, commanded=True)
        else:
            assert grant is None  # nothing to say between control instants
        if bar.waiting_for(t + P):
            held.append(k + 1)
    # the simulation waits exactly at the control instants (states 4, 8, ...)
    assert held == [k for k in range(1, 41) if k % 4 == 0]


def test_a_command_announced_by_an_ack_must_arrive_before_the_period() -> None:
    bar = Barrier()
    bar.ack("c", "ctl", 0, to_ns(0.02), commanded=True)  # ack arrived before the command
    assert [f.name for f in bar.waiting_for(0)] == ["ctl"]
    bar.command(0)
    assert bar.waiting_for(0) == []
    assert bar.waiting_for(to_ns(0.015)) == []
    assert [f.name for f in bar.waiting_for(to_ns(0.02))] == ["ctl"]  # granted up to 0.02 only


def test_stamps_within_eps_are_the_same_state() -> None:
    bar = Barrier()
    bar.ack("c", "ctl", 0, to_ns(0.02), commanded=False)
    assert bar.waiting_for(to_ns(0.02) - EPS_NS // 2)  # 0.02 s rounded 1 ns off is still 0.02
    pol = AckPolicy()
    pol.on_state(0, to_ns(0.02))
    assert pol.on_state(to_ns(0.02) - 1) is not None  # the follower acks it too (no deadlock)


def test_follower_always_acks_a_state_at_or_past_its_grant() -> None:
    """Whatever next instant the follower announces, the state at which the simulation waits gets
    an ack, and the grant moves past that state."""
    pol = AckPolicy()
    assert pol.on_state(0, to_ns(0.01)) == to_ns(0.01)
    assert pol.on_state(P) is None
    g = pol.on_state(2 * P, to_ns(0.01))  # next instant not past the state itself
    assert g is not None and g > 2 * P
    assert pol.on_state(3 * P) is not None  # the simulation waits at 3P: ack


def test_observer_acks_every_half_window_and_grants_a_window() -> None:
    w = to_ns(0.1)
    pol = AckPolicy(window_ns=w, every_ns=w // 2)
    acks = [k for k in range(100) if pol.on_state(k * P) is not None]
    assert acks == list(range(0, 100, 10))  # every 0.05 s of simulation time
    assert pol.grant_ns == 90 * P + w


def test_time_going_back_resets_the_follower() -> None:
    pol = AckPolicy()
    pol.on_state(to_ns(5.0), to_ns(5.1))
    assert pol.on_state(0, to_ns(0.02)) == to_ns(0.02)  # a restarted simulation is acked at once
    bar = Barrier()
    bar.ack("c", "ctl", to_ns(5.0), to_ns(5.02), commanded=True)
    bar.command(to_ns(5.0))
    bar.ack("c", "ctl", 0, to_ns(0.02), commanded=False)
    assert bar.waiting_for(to_ns(0.01)) == []


def test_dead_follower_does_not_hold_and_rejoins_with_an_ack() -> None:
    bar = Barrier()
    bar.ack("a", "est", 0, to_ns(0.1), False)
    bar.ack("b", "rec", 0, to_ns(0.1), False)
    assert len(bar.waiting_for(to_ns(0.1))) == 2
    assert bar.lost("b") is not None
    assert bar.lost("b") is None  # once
    assert [f.name for f in bar.waiting_for(to_ns(0.1))] == ["est"]
    assert [f.name for f in bar.dead()] == ["rec"]
    assert bar.ack("b", "rec", to_ns(0.1), to_ns(0.2), False)  # alive again: rejoins
    assert [f.name for f in bar.live()] == ["est", "rec"]


def test_expected_follower_that_never_acks_can_be_given_up() -> None:
    bar = Barrier()
    bar.expect("x")
    assert bar.waiting_for(0)
    assert bar.give_up("x")
    assert bar.waiting_for(0) == []
    assert not bar.give_up("x")
    bar.ack("x", "late", to_ns(1.0), to_ns(1.1), False)  # joins with its first ack
    assert bar.waiting_for(to_ns(1.1))


def test_a_follower_that_never_acked_and_was_not_expected_does_not_hold() -> None:
    bar = Barrier()
    bar.ack("a", "est", 0, to_ns(0.1), False)
    bar.followers.setdefault("b", type(bar.followers["a"])("b"))  # discovered, no ack yet
    assert [f.name for f in bar.waiting_for(to_ns(0.1))] == ["est"]


def test_cdr_stamp_of_a_serialized_header() -> None:
    data = bytes([0, 1, 0, 0]) + struct.pack("<iI", 12, 345) + b"\0" * 8
    assert cdr_stamp_ns(data) == 12_000_000_345
    data_be = bytes([0, 0, 0, 0]) + struct.pack(">iI", 3, 7) + b"\0" * 8
    assert cdr_stamp_ns(data_be) == 3_000_000_007
    assert cdr_stamp_ns(b"\0" * 6) is None


def test_cdr_stamp_matches_rclpy_serialization() -> None:
    from rclpy.serialization import serialize_message
    from shimmy_msgs.msg import WheelStates

    from shimmy_ros.nodes.convert import seconds_to_stamp

    m = WheelStates()
    seconds_to_stamp(12.345, m.header.stamp)
    assert cdr_stamp_ns(serialize_message(m)) == to_ns(12.345)


def test_holds_agrees_with_waiting_for() -> None:
    """The cached per-cycle check gives the same answer as the full one after every change."""
    bar = Barrier()
    bar.expect("a")
    events = [("ack", "a", 0, to_ns(0.02), True), ("cmd", 0), ("ack", "b", 0, to_ns(0.1), False),
              ("cmd", to_ns(0.02)), ("ack", "a", to_ns(0.02), to_ns(0.04), True), ("lost", "b"),
              ("ack", "b", to_ns(0.1), to_ns(0.2), False), ("cmd", to_ns(0.04))]
    for ev in events:
        if ev[0] == "ack":
            bar.ack(ev[1], ev[1], ev[2], ev[3], ev[4])
        elif ev[0] == "cmd":
            bar.command(ev[1])
        else:
            bar.lost(ev[1])
        for k in range(0, 60):
            t = k * P
            assert bar.holds(t) == bool(bar.waiting_for(t)), (ev, t)


def test_a_simulation_waits_only_for_the_followers_of_its_own_namespace() -> None:
    from shimmy_ros.nodes.lockstep import same_vehicle

    assert same_vehicle("/steer_by_wire/step_ack", "/")
    assert same_vehicle("/recorder/step_ack", "")
    assert same_vehicle("/car2/steer_by_wire/step_ack", "/car2")
    assert same_vehicle("/fleet/car2/ctrl/step_ack", "/fleet/car2/")
    assert not same_vehicle("/car2/steer_by_wire/step_ack", "/")  # another vehicle's follower
    assert not same_vehicle("/steer_by_wire/step_ack", "/car2")
    assert not same_vehicle("/fleet/car2/ctrl/step_ack", "/fleet")
