"""The process supervisor (shimmy_ros/supervisor.py) with plain Python children (no ROS): prefixed
output, readiness, start order, ordered stop, the SIGINT → SIGTERM → SIGKILL escalation, statuses."""

from __future__ import annotations

import io
import signal
import sys
from pathlib import Path

import pytest

from shimmy_ros import suite
from shimmy_ros.supervisor import Escalation, Supervisor, describe_status

# a child that prints "ready", then on SIGINT prints "bye NAME" and exits with status RC
POLITE = ("import signal, sys, time\n"
          "name, rc = sys.argv[1], int(sys.argv[2])\n"
          "signal.signal(signal.SIGINT, lambda *a: (print('bye', name, flush=True), sys.exit(rc)))\n"
          "print('ready', flush=True)\n"
          "while True: time.sleep(0.05)\n")


def polite(name: str, rc: int = 0) -> list[str]:
    return [sys.executable, "-c", POLITE, name, str(rc)]


def test_output_readiness_and_ordered_stop(tmp_path: Path) -> None:
    out = io.StringIO()
    sup = Supervisor("test", out=out, escalation=Escalation(interrupt=20.0, terminate=5.0, kill=5.0))
    for name in ("a", "b", "c"):
        child = sup.start(name, polite(name), log_path=tmp_path / f"{name}.log")
        assert child.wait_for_output("ready", 30.0), child.output()
    statuses = sup.stop(("b", "a"))  # then the rest (c) in reverse start order
    assert statuses == {"b": 0, "a": 0, "c": 0}
    text = out.getvalue()
    assert text.index("stopping b (SIGINT)") < text.index("stopping a (SIGINT)") < text.index("stopping c (SIGINT)")
    assert "[a               ] bye a" in text and "[test            ] c exited with status 0" in text
    assert (tmp_path / "b.log").read_text().splitlines()[-2:] == ["bye b", "[supervisor] b exited with status 0"]
    assert all(not c.forced and c.signals_sent == ["SIGINT"] for c in sup.children)


def test_escalation_and_statuses() -> None:
    sup = Supervisor("test", out=io.StringIO(), escalation=Escalation(interrupt=0.5, terminate=0.5, kill=5.0))
    stubborn = sup.start("stubborn", [sys.executable, "-c", "import signal, time\n"
                                      "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
                                      "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
                                      "print('ready', flush=True)\ntime.sleep(60)"])
    failing = sup.start("failing", polite("failing", 3))
    assert stubborn.wait_for_output("ready", 30.0) and failing.wait_for_output("ready", 30.0)
    statuses = sup.stop()
    assert statuses == {"failing": 3, "stubborn": -signal.SIGKILL}
    assert stubborn.forced and stubborn.signals_sent == ["SIGINT", "SIGTERM", "SIGKILL"]
    assert describe_status(-signal.SIGKILL) == "killed by SIGKILL" and describe_status(2) == "exited with status 2"
    assert stubborn.status_text() == "killed by SIGKILL (forced)"


def test_poll_reports_an_ended_child_once() -> None:
    sup = Supervisor("test", out=io.StringIO())
    c = sup.start("short", [sys.executable, "-c", "raise SystemExit(2)"])
    assert c.wait(30.0) == 2
    assert sup.poll() is c and sup.poll() is None
    assert sup.stop() == {"short": 2}


@pytest.mark.parametrize("statuses, forced, first, rc", [
    ({"chassis_sim": 0, "recorder": 0}, {}, None, 0),
    ({"chassis_sim": 0, "shimmy_estimator": -9}, {}, "shimmy_estimator", 1),  # SIGKILLed follower: 1, not 247
    ({"chassis_sim": 2}, {}, "chassis_sim", 2),
    ({"chassis_sim": 0, "recorder": 0}, {"recorder": True}, None, 1),
])
def test_bringup_exit_status(statuses: dict[str, int], forced: dict[str, bool], first: str | None, rc: int) -> None:
    assert suite.suite_exit_status(statuses, forced, first) == rc
