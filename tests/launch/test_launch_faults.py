"""``scaffold launch --on-failure continue`` against real faults: a robot process killed with
SIGKILL mid-flight, and the router killed mid-run. Real processes, the real cflib, free ports."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from scaffold_agents.launch.child import LaunchChild
from tests.fleets import shortened_pair
from tests.launch.test_launch import _leftovers

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions



def launch_pair(tmp_path: Path, timeout_s: float = 90) -> LaunchChild:
    """``scaffold launch`` of the shortened pair as a child process (scaffold_agents/launch/child.py)."""
    return LaunchChild(shortened_pair(tmp_path), tmp_path / "run", timeout_s)


def test_a_killed_robot_is_reported_and_the_other_finishes_at_its_goal(tmp_path):
    launch = launch_pair(tmp_path)
    try:
        launch.wait_line("cf1 airborne", 120)
        launch.wait_line("cf2 airborne", 30)
        time.sleep(2.0)  # mid-flight, on the way to the crossing
        victim = launch.pid_of("scaffold_agents.cli robot", "--id cf1")
        os.kill(victim, signal.SIGKILL)
        metrics = launch.result()
    finally:
        launch.close()
    assert any(f"cf1 process died (pid {victim}, killed by SIGKILL)" in line for line in launch.lines), launch.lines
    assert metrics["outcome"] == "completed", metrics
    assert metrics["launch"]["robots_died"] == ["cf1"]
    assert [(f["process"], f["pid"], f["how"]) for f in metrics["launch"]["failures"]] == \
        [("robot-cf1", victim, "killed by SIGKILL")]
    assert metrics["per_robot"]["cf2"]["at_goal"], metrics["per_robot"]
    assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}
    assert not _leftovers(str(tmp_path)), "processes left behind"


def test_a_killed_router_is_restarted_and_the_run_goes_on(tmp_path):
    launch = launch_pair(tmp_path)
    try:
        launch.wait_line("cf1 airborne", 120)
        launch.wait_line("cf2 airborne", 30)
        time.sleep(1.0)
        router = launch.pid_of("scaffold_agents.cli router ")
        os.kill(router, signal.SIGKILL)
        launch.wait_line("router back", 30)
        metrics = launch.result()
    finally:
        launch.close()
    assert metrics["outcome"] == "completed", (metrics, launch.lines[-30:])
    assert metrics["launch"]["restarts"] == {"router": 1}
    assert [f["process"] for f in metrics["launch"]["failures"]] == ["router"]
    # Both held, landed blind or flew on, and then reached their goals after the router came back.
    assert metrics["robots_at_goal"] == 2, metrics["per_robot"]
    assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}
    assert not _leftovers(str(tmp_path)), "processes left behind"
