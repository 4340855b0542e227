"""Lock-step fast mode over DDS, with real processes (chassis_sim, shimmy_estimator,
steer_by_wire, recorder): what was recorded is compared, never when it arrived.

1. The same closed loop (lane keeping after a steer-angle offset on the front wheels, 10 m/s,
   3 s) in real time and in lock-step fast mode gives the same trajectory. In lock-step the
   command computed from the state at t is in force from t for exactly one publish period (the
   echo `WheelStates.steer_reference` of every state equals the newest command stamped before
   it); in real time that holds whenever the state -> command round trip is shorter than a
   period (≈ 1 ms against 5 ms), a late command is applied one period later. Tolerance: the
   trajectories agree to TOL_* when every real-time command was on time (the same floating-point
   operations: identity is what is seen); each period in which the real-time run had a late
   command in force adds at most LATE_*: 1.5 × the worst deviation that one command applied one
   period late causes in this scenario (offline, the core's vehicle and steering law: θ 3.0e-5
   rad, Y 1.2e-5 m, ψ 2.9e-6 rad; all 150 commands late: θ 3.2e-4 rad, so the effect is
   sub-additive and the linear bound safe). The estimator is in the loop as a follower, but its
   influence on the law (alarm feedback scaling, cut-off from the estimated frequency) is switched
   off, so that a late estimate in real time on a loaded machine cannot move the real-time run
   outside the bound; in lock-step that path is ordered too (docs/nodes.md).
   In lock-step also: recorded counts == published counts, 0 stale commands, commands every
   1/rate with no gap.
2. A follower SIGKILLed mid-run: the simulation goes on without it (liveliness lost, a warning),
   reaches its duration and ends; the recorder's bag is complete.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shimmy_ros.recording.reader import Recording

ROOT = Path(__file__).resolve().parents[1]
PARAMS = str(ROOT / "config" / "shimmy.yaml")
RATE = 200.0  # state topics [Hz]
CONTROL_RATE = 50.0  # steer_by_wire [Hz]
DURATION = 3.0
SPEED = 10.0
THETA0 = "[0.03,0.03,0.0,0.0]"
TOPICS = ["/chassis/wheel_states", "/chassis/body_state", "/steering/command", "/shimmy/estimate"]
TOL_THETA = 1e-9  # rad, all commands on time
TOL_Y = 1e-9  # m
TOL_PSI = 1e-9  # rad
LATE_THETA = 4.5e-5  # rad per period with a late command in force (1.5 x the worst single one)
LATE_Y = 1.8e-5  # m
LATE_PSI = 4.5e-6  # rad
SBW = ["-p", "filter.min_amplitude:=1.0", "-p", "alarm.warn_feedback_scale:=1.0",
       "-p", "alarm.shimmy_feedback_scale:=1.0"]  # the estimate does not change the law


def ros(*extra: str) -> list[str]:
    return ["--ros-args", "--params-file", PARAMS, *extra]


def run_suite(start: Any, out: Path, fast: bool, duration: float = DURATION, kill: str | None = None,
              extra: tuple[str, ...] = ()) -> tuple[Recording, str, dict[str, Any]]:
    """Followers first, chassis_sim last (waiting for the three of them); returns the bag, the
    simulation's output and the processes."""
    tag = "fast" if fast else "rt"
    rec = start(["-m", "shimmy_ros.nodes.recorder", "-o", str(out), "--topics", *TOPICS], name=f"rec_{tag}")
    est = start(["-m", "shimmy_ros.nodes.shimmy_estimator", *ros()], name=f"est_{tag}")
    sbw = start(["-m", "shimmy_ros.nodes.steer_by_wire", "--mode", "lane_keeping", *ros(*SBW)], name=f"sbw_{tag}")
    procs = {"recorder": rec, "shimmy_estimator": est, "steer_by_wire": sbw}
    for p in procs.values():
        assert p.wait_for_output("ready" if p is not rec else "recording", 120), p.output()
    sim_args = ["-m", "shimmy_ros.nodes.chassis_sim", "--speed", str(SPEED), "--duration", str(duration)]
    if fast:
        sim_args.append("--fast")
    sim = start([*sim_args, *ros("-p", "wait_for_subscribers:=3", "-p", "wait_timeout:=60.0",
                                 "-p", f"simulation.initial_steer_angle:={THETA0}",
                                 "-p", "nes.enabled:=[false,false,false,false]", *extra)], name=f"sim_{tag}")
    procs["chassis_sim"] = sim
    if kill is not None:
        assert sim.wait_for_output("lock-step followers", 120), sim.output()
        victim = procs[kill]
        time.sleep(1.0)  # mid-run: the run is capped to take duration / max_real_time_factor of wall time
        victim.proc.send_signal(signal.SIGKILL)
        victim.proc.wait(timeout=10)
    rc = sim.wait(timeout=300)
    assert rc == 0, sim.output()
    for name in ("steer_by_wire", "shimmy_estimator", "recorder"):
        if procs[name].poll() is None:
            time.sleep(0.5 if name == "recorder" else 0.0)
            procs[name].stop(timeout=20)
    bags = sorted(out.iterdir())
    assert len(bags) == 1, bags
    return Recording(bags[0]), sim.output(), procs


def ns(t: np.ndarray) -> np.ndarray:
    return np.round(t * 1e9).astype(np.int64)


def hold_violations(rec: Recording) -> tuple[int, int]:
    """States whose steer_reference is not the newest command stamped before them (the command
    computed from the previous control instant's state), and the number checked."""
    w = rec.arrays("/chassis/wheel_states")
    c = rec.arrays("/steering/command")
    tc, refs = ns(c["t"]), c["steer_reference"]
    bad = checked = 0
    for t, echo in zip(ns(w["t"]), w["steer_reference"], strict=True):
        k = np.searchsorted(tc, t, side="left") - 1  # newest command stamped before t
        if k < 0:
            continue
        checked += 1
        if not np.array_equal(echo, refs[k]):
            bad += 1
    return bad, checked


def trajectory(rec: Recording) -> dict[str, np.ndarray]:
    b = rec.arrays("/chassis/body_state")
    w = rec.arrays("/chassis/wheel_states")
    assert np.array_equal(ns(b["t"]), ns(w["t"]))
    return {"t": ns(b["t"]), "y": b["y"], "heading": b["heading"], "theta": w["steer_angle"]}


@pytest.mark.timeout(600)
def test_realtime_and_lockstep_give_the_same_trajectory(start_ros_python, tmp_path: Path) -> None:
    n_states = int(round(DURATION * RATE)) + 1
    n_commands = int(round(DURATION * CONTROL_RATE)) + 1
    fast, fast_out, _ = run_suite(start_ros_python, tmp_path / "fast", fast=True)
    rt, _rt_out, _ = run_suite(start_ros_python, tmp_path / "rt", fast=False)

    # lock-step: nothing lost, nothing stale, no gap, the command in force is exactly the last one
    assert "lock-step followers" in fast_out
    assert fast.message_count("/chassis/wheel_states") == n_states
    assert fast.message_count("/chassis/body_state") == n_states
    c = fast.arrays("/steering/command")
    assert np.array_equal(np.diff(ns(c["t"])), np.full(len(c["t"]) - 1, round(1e9 / CONTROL_RATE)))
    assert len(c["t"]) == n_commands
    assert "stale" not in fast_out, fast_out
    bad, checked = hold_violations(fast)
    assert checked == n_states - 1 and bad == 0

    # real time: the same states; the late commands (if any) bound the difference
    assert rt.message_count("/chassis/wheel_states") == n_states
    late, checked_rt = hold_violations(rt)
    a, b = trajectory(fast), trajectory(rt)
    assert np.array_equal(a["t"], b["t"])
    d_theta = float(np.abs(a["theta"] - b["theta"]).max())
    d_y = float(np.abs(a["y"] - b["y"]).max())
    d_psi = float(np.abs(a["heading"] - b["heading"]).max())
    print(f"real time: {late} of {checked_rt} periods with a late command; max |dθ| {d_theta:.3g} rad, "
          f"|dY| {d_y:.3g} m, |dψ| {d_psi:.3g} rad")
    # the scenario is not trivial: the loop moves the vehicle and the wheels
    assert np.abs(a["theta"]).max() > 0.01 and np.abs(a["y"]).max() > 1e-3
    assert d_theta <= TOL_THETA + late * LATE_THETA
    assert d_y <= TOL_Y + late * LATE_Y
    assert d_psi <= TOL_PSI + late * LATE_PSI


@pytest.mark.timeout(600)
def test_sigkilled_follower_does_not_hold_the_simulation(start_ros_python, tmp_path: Path) -> None:
    duration = 15.0  # at most 5x real time: >= 3 s of wall time, the estimator is killed after 1 s
    rec, out, procs = run_suite(start_ros_python, tmp_path / "bag", fast=True, duration=duration,
                                kill="shimmy_estimator", extra=("-p", "max_real_time_factor:=5.0"))
    assert procs["shimmy_estimator"].proc.returncode == -signal.SIGKILL
    assert "duration reached" in out
    assert "shimmy_estimator lost its liveliness" in out, out
    n_states = int(round(duration * RATE)) + 1
    assert rec.message_count("/chassis/wheel_states") == n_states  # the live recorder got everything
    assert "within 30 s" not in out  # the end-of-run flush did not wait for the dead reader's acks


@pytest.mark.timeout(600)
def test_external_controller_as_a_lockstep_follower(start_ros_python, tmp_path: Path) -> None:
    """tests/minimal_controller.py --lockstep answers every body state: the simulation waits for
    each answer, so even the first period (from t = 0) runs with the controller's reference."""
    duration, ref = 2.0, [0.02, 0.02, 0.0, 0.0]
    out = tmp_path / "bag"
    rec = start_ros_python(["-m", "shimmy_ros.nodes.recorder", "-o", str(out), "--topics",
                            "/chassis/wheel_states", "/steering/command"], name="rec")
    ctl = start_ros_python([str(ROOT / "tests" / "minimal_controller.py"), "--reference", *map(str, ref),
                            "--lockstep"], name="ctl")
    assert rec.wait_for_output("recording", 120) and ctl.wait_for_output("lock-step follower", 120)
    sim = start_ros_python(["-m", "shimmy_ros.nodes.chassis_sim", "--fast", "--speed", str(SPEED), "--duration",
                            str(duration), *ros("-p", "wait_for_subscribers:=2", "-p", "wait_timeout:=60.0")],
                           name="sim")
    assert sim.wait(timeout=300) == 0, sim.output()
    ctl.stop(timeout=20)
    time.sleep(0.5)
    rec.stop(timeout=20)
    r = Recording(next(out.iterdir()))
    n = int(round(duration * RATE)) + 1
    w = r.arrays("/chassis/wheel_states")
    assert len(w["t"]) == n and r.message_count("/steering/command") >= n - 1
    assert np.array_equal(w["steer_reference"][1:], np.tile(ref, (n - 1, 1)))  # from the first period on
    assert "stale" not in sim.output()
