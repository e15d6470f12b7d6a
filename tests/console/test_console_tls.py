"""``scaffold console`` on a TLS fleet: a real router with access control, the console as its own process holding
the operator's certificate; its view reads the robots' plans, its e-stop reaches the robots on the operator's own
command key, and a sender without a certificate is refused before anything is served."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest

from scaffold_agents.launch.processes import wait_tcp
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from tests.security.conftest import make_secure_fleet
from tests.util import Inbox, wait_for

pytestmark = pytest.mark.process  # a router, a console process, openssl-made keys


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    fleet = make_secure_fleet(tmp_path_factory.mktemp("tls-console"))
    yield fleet
    fleet.group.stop_all(5.0)


def _plan(robot_id: str) -> wire.Plan:
    t = time.time()
    return wire.Plan(robot_id=robot_id, priority=0, seq=3, made_at=t, committed_until=t + 0.6,
                     times=np.array([t, t + 2.0]), positions=np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]]),
                     velocities=np.zeros((2, 3)), teb_m=(0.1, 0.1, 0.1), body_radius_m=0.1, speed_limit_mps=0.4,
                     goal=(2.0, 1.0, 1.0))


def test_the_console_reads_and_orders_as_the_operator_s_certificate(secure):
    port = free_port()
    console = secure.group.start("console", [sys.executable, "-m", "scaffold_agents.cli", "console", "--fleet",
                                             str(secure.path), "--port", str(port), "--sender", "alice"])
    assert wait_tcp("127.0.0.1", port, 30, console), console.tail()
    commands = Inbox()
    with Transport.open(secure.fleet.zenoh, identity="robot-cf1") as robot:
        robot.subscribe(keys.commands_to(secure.fleet.name, keys.ALL), commands, expected=wire.Command)

        def plan_seen() -> bool:
            robot.publish(keys.plan(secure.fleet.name, "cf1"), _plan("cf1"))
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/view", timeout=5) as response:
                return json.loads(response.read())["robots"][0]["plan_seq"] == 3

        assert wait_for(plan_seen, timeout=15, period=0.3), console.tail()
        request = urllib.request.Request(f"http://127.0.0.1:{port}/api/command", method="POST",
                                         data=json.dumps({"target": "all", "action": "estop"}).encode())
        with urllib.request.urlopen(request, timeout=5) as response:
            assert response.status == 200
        assert wait_for(lambda: len(commands) >= 1, timeout=5), console.tail()
    received = commands.snapshot()[0]
    assert received.key == keys.command(secure.fleet.name, keys.ALL, "alice")
    assert received.message.sender == "alice" and received.message.action == "estop"
    secure.group.stop(console, 10.0)


def test_a_sender_without_a_certificate_is_refused(secure):
    proc = subprocess.run([sys.executable, "-m", "scaffold_agents.cli", "console", "--fleet", str(secure.path),
                           "--port", str(free_port()), "--sender", "mallory"],
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert "operator-mallory" in proc.stderr
