"""The pair scenario flown with TLS and access control on: every process its own certificate.

The processes are started the way ``scaffold launch`` starts them (router,
recorder, simulated lab, one robot process per drone, a monitor), each with
``SCAFFOLD_IDENTITY`` naming its certificate, because the launcher does not
hand out identities yet. The run is scored from the recorder's log by the
same report code as ``scaffold launch``.
"""

from __future__ import annotations

import threading
import time

import pytest

from scaffold_agents.launch.processes import scaffold_command, wait_crtp, wait_log_line
from scaffold_agents.record.report import write_report
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.transport import Received, Transport
from tests.security.conftest import make_secure_fleet

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions


def test_pair_flies_over_tls_with_zero_collisions(tmp_path):
    fleet = make_secure_fleet(tmp_path / "fleet")
    group, path = fleet.group, str(fleet.path)
    run_dir = tmp_path / "run"
    statuses: dict[str, wire.Status] = {}
    lock = threading.Lock()
    monitor = None

    def on_status(received: Received) -> None:
        with lock:
            statuses[received.message.robot_id] = received.message

    try:
        recorder = group.start("recorder", scaffold_command("record", "--fleet", path, "--out", str(run_dir)),
                               env={"SCAFFOLD_IDENTITY": "recorder"})
        assert wait_log_line(recorder, "recording", 30), recorder.tail()
        sim = group.start("sim", scaffold_command("sim", "--fleet", path), env={"SCAFFOLD_IDENTITY": "lab"})
        for robot in fleet.fleet.robots:
            assert wait_crtp("127.0.0.1", robot.udp_port, 30, sim), sim.tail()
        monitor = Transport.open(fleet.fleet.zenoh, identity="monitor")
        monitor.subscribe(keys.statuses_all(fleet.fleet.name), on_status, expected=wire.Status)
        robots = [group.start(f"robot-{r.id}", scaffold_command("robot", "--fleet", path, "--id", r.id),
                              env={"SCAFFOLD_IDENTITY": f"robot-{r.id}"})
                  for r in sorted(fleet.fleet.robots, key=lambda r: r.priority)]
        # Done when both have landed; a robot that reached its goal but is still landing when the time
        # is up counts as arrived (landing is the planner's business, not the link's).
        deadline = time.monotonic() + 120
        landed = False
        while time.monotonic() < deadline and not landed:
            dead = group.died_unexpectedly()
            assert dead is None, f"{dead.name} died:\n{dead.tail(20)}"
            with lock:
                landed = len(statuses) == 2 and all(s.mode == "landed" for s in statuses.values())
            time.sleep(0.2)
        with lock:
            final = dict(statuses)
        for child in robots:
            group.stop(child, 12.0)
        for child in (sim, recorder):
            group.stop(child, 8.0)
    finally:
        if monitor is not None:
            monitor.close()
        group.stop_all(5.0)
    metrics = write_report(run_dir, figures=False)
    shown = ("robots_reporting_goal", "robots_at_goal", "collisions", "min_sep_robot_robot_m",
             "min_sep_robot_human_m", "mission_time_s", "teb_violations", "rejected_messages",
             "message_age_ms_p99_by_source")
    print("pair over TLS:", "landed" if landed else "not both landed in 120 s", {k: metrics.get(k) for k in shown})
    # Each robot heard its peer through the router's rules, and nothing it received was refused.
    for rid, other in (("cf1", "cf2"), ("cf2", "cf1")):
        assert other in final[rid].message_ages_ms and "mocap" in final[rid].message_ages_ms
        assert sum(final[rid].rejected.values()) == 0, final[rid].rejected
    # If this fails, compare tests/launch/test_launch.py::test_pair_flies_crosses_and_lands: the same
    # scenario over plain TCP.
    assert len(final) == 2 and all(s.goal_reached for s in final.values()), \
        {rid: (s.mode, s.goal_reached, s.position, s.detail) for rid, s in final.items()}
    assert metrics["robots_reporting_goal"] == 2, metrics
    assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}
    assert metrics["rejected_messages"] == {}
