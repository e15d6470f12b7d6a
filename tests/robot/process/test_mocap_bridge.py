"""A robot process consumes the mocap bridge's poses exactly as it does the simulated lab's."""

from __future__ import annotations

import os
import signal
import time

import pytest

from scaffold_agents.launch.processes import scaffold_command
from scaffold_agents.runtime.net import free_port
from tests.fleets import free_udp_ports

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions


def _fleet(tmp_path):
    router, udp = free_port(), free_udp_ports(1)[0]
    path = tmp_path / "bridge.toml"
    # The lab serves the Crazyflie but its own mocap never sees cf1 (occluded for good): the
    # bridge's mock backend (the real motioncapture package) is cf1's only pose source.
    path.write_text(f"""
name = "lab"
[arena]
min = [0.0, 0.0, 0.0]
max = [6.0, 6.0, 2.5]
[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:{udp}"
start = [1.0, 1.0, 0.0]
goal = [5.0, 5.0, 0.0]
[[mocap.occlusions]]
body = "cf1"
start_s = 0.0
duration_s = 100000.0
[zenoh]
mode = "client"
connect = ["tcp/127.0.0.1:{router}"]
router = "tcp/127.0.0.1:{router}"
""")
    return path


def test_robot_uses_bridge_poses_and_will_not_fly_once_they_stop(lab_factory, tmp_path):
    fleet_path = _fleet(tmp_path)
    lab = lab_factory(fleet_path)
    bridge = lab.group.start("mocap", scaffold_command(
        "mocap", "--fleet", str(fleet_path), "--system", "mock", "--status-period", "0.5"))
    lab.start_robot("cf1", "--wait-for-takeoff")

    def mocap_age_ms():
        status = lab.watch.last_status("cf1")
        return status.message_ages_ms.get("mocap") if status else None

    lab.watch.wait(lambda: lab.watch.mode("cf1") == "grounded" and (mocap_age_ms() or 1e9) < 50, 60,
                   "cf1 grounded on fresh bridge poses")
    status = lab.watch.last_status("cf1")
    assert abs(status.position[0] - 1.0) < 0.01 and abs(status.position[1] - 1.0) < 0.01
    assert sum(status.rejected.values()) == 0
    # The bridge dies: no fresh pose, so a takeoff order is not obeyed.
    os.kill(bridge.pid, signal.SIGKILL)
    bridge.expected_exit = True
    time.sleep(1.0)
    lab.command("cf1", "takeoff")
    time.sleep(2.0)
    assert lab.watch.mode("cf1") == "grounded"
    assert lab.watch.truth_position("cf1")[2] < 0.05
