"""What the launcher does with a dead child (``--on-failure``), with real OS processes."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from scaffold_agents.errors import UserError
from scaffold_agents.launch.processes import ProcessGroup
from scaffold_agents.launch.supervise import Supervisor

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions

SLEEPER = ["sleep", "60"]


@pytest.fixture
def group(tmp_path):
    group = ProcessGroup(tmp_path / "logs")
    yield group
    group.stop_all(2.0)


def _supervisor(group: ProcessGroup, on_failure: str, said: list[str]) -> Supervisor:
    return Supervisor(group, on_failure, said.append, lambda: 1.0, threading.Event())


def _kill(child) -> None:
    os.kill(child.pid, signal.SIGKILL)
    child.proc.wait(timeout=5)


def test_continue_reports_a_dead_robot_and_restarts_a_service(group):
    said: list[str] = []
    supervisor = _supervisor(group, "continue", said)
    router = supervisor.supervise("router", lambda: group.start("router", SLEEPER))
    robot = group.start("robot-cf1", SLEEPER)
    _kill(robot)
    _kill(router)
    started = time.monotonic()
    assert supervisor.check() is None
    assert time.monotonic() - started >= 0.5  # the first backoff
    assert supervisor.dead_robots == {"cf1"} and supervisor.restarts == {"router": 1}
    assert [(f["process"], f["how"]) for f in supervisor.failures] == \
        [("router", "killed by SIGKILL"), ("robot-cf1", "killed by SIGKILL")]  # in start order
    assert any("cf1 process died" in line for line in said) and any("router back" in line for line in said)
    assert [c.returncode() for c in group.children if c.name == "router"][-1] is None  # a new router runs
    assert supervisor.check() is None  # each death is dealt with once


def test_stop_ends_the_run_at_the_first_death_and_the_recorder_always_does(group):
    said: list[str] = []
    supervisor = _supervisor(group, "stop", said)
    _kill(group.start("robot-cf1", SLEEPER))
    assert "robot-cf1" in supervisor.check()
    supervisor = _supervisor(group, "continue", said)
    _kill(group.start("recorder", SLEEPER))
    assert "cannot go on without it" in supervisor.check()
    with pytest.raises(UserError, match="--on-failure"):
        _supervisor(group, "carry-on", said)
