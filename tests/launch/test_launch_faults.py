"""``scaffold launch --on-failure continue`` against real faults: a robot process killed with
SIGKILL mid-flight, and the router killed mid-run. Real processes, the real cflib, free ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.fleets import localized_fleet
from tests.launch.test_launch import _leftovers

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions

# The pair's crossing, shortened (5 m each instead of 7.2) to keep the suite short.
SHORTER = {"goal = [7.0, 5.0, 0.0]": "goal = [5.0, 4.0, 0.0]", "goal = [7.0, 1.0, 0.0]": "goal = [5.0, 2.0, 0.0]"}


class Launch:
    """``scaffold launch`` as a child process; its progress lines collected as they come."""

    def __init__(self, tmp_path: Path, timeout_s: float = 90) -> None:
        fleet = localized_fleet("pair", tmp_path, replace=SHORTER)
        self.out = tmp_path / "run"
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "scaffold_agents.cli", "launch", "--fleet", str(fleet), "--out", str(self.out),
             "--timeout", str(timeout_s), "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
            start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip())

    def wait_line(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.proc.poll() is None:
            found = [line for line in self.lines if text in line]
            if found:
                return found[0]
            time.sleep(0.05)
        raise AssertionError(f"no progress line with {text!r} in {timeout_s:g} s:\n" + "\n".join(self.lines[-30:]))

    def pid_of(self, *markers: str) -> int:
        """The PID of the launch's child whose command line holds every marker."""
        for line in _leftovers(str(self.out)):
            pid, _, cmdline = line.partition(": ")
            if all(marker in cmdline for marker in markers):
                return int(pid)
        raise AssertionError(f"no process with {markers}")

    def result(self, timeout_s: float = 200) -> dict:
        try:
            # Not communicate(): it would read stderr too, racing the reader thread for the
            # progress lines (the "process died" line went to communicate() and was lost).
            # stdout is one JSON line, so the child never blocks on it.
            self.proc.wait(timeout=timeout_s)
            stdout = self.proc.stdout.read()
        finally:
            self.close()
        assert stdout.strip(), "\n".join(self.lines[-40:])
        return json.loads(stdout.strip().splitlines()[-1])

    def close(self) -> None:
        if self.proc.poll() is None:  # by its PID (it stops its own children by theirs)
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
        self._reader.join(timeout=5)


def test_a_killed_robot_is_reported_and_the_other_finishes_at_its_goal(tmp_path):
    launch = Launch(tmp_path)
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
    launch = Launch(tmp_path)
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
