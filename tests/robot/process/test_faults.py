"""Faults handled on purpose, with real processes: e-stop, a killed peer, hostile messages, mocap loss."""

from __future__ import annotations

import os
import random
import signal
import time

import numpy as np
import pytest

from scaffold_agents.launch.localize import free_udp_ports
from scaffold_agents.runtime import control, keys, wire
from tests.fleets import shortened_pair

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions

AIRBORNE_Z = 0.6


def _airborne(lab, robot_id):
    position = lab.watch.truth_position(robot_id)
    return position is not None and position[2] > AIRBORNE_Z


def test_estop_on_all_stops_every_drone_within_100_ms(lab_factory, tmp_path):
    lab = lab_factory(shortened_pair(tmp_path))
    for robot in lab.fleet.robots:
        lab.start_robot(robot.id)
    lab.watch.wait(lambda: all(_airborne(lab, r.id) for r in lab.fleet.robots), 60, "both drones airborne")
    time.sleep(1.0)
    sent_at = lab.command("all", "estop")
    lab.watch.wait(lambda: all(lab.watch.mode(r.id) == "estopped" for r in lab.fleet.robots), 5, "estopped")
    time.sleep(0.5)
    truths = [t for t in lab.watch.truth_history() if t.t >= sent_at - 0.05]
    robot_rows = [truths[0].ids.index(r.id) for r in lab.fleet.robots]
    off_at = []
    for row in robot_rows:
        first_off = next(t.t for t in truths if not t.motors_on[row])
        off_at.append(first_off - sent_at)
    assert max(off_at) < 0.100, f"motors off {np.round(off_at, 3)} s after the e-stop"
    # Latching: a takeoff afterwards changes nothing.
    lab.command("all", "takeoff")
    time.sleep(1.0)
    assert all(lab.watch.mode(r.id) == "estopped" for r in lab.fleet.robots)
    final = lab.watch.truth_history()[-1]
    assert not any(final.motors_on[row] for row in robot_rows)


def test_killed_peer_is_avoided_and_the_other_finishes(lab_factory, tmp_path):
    lab = lab_factory(shortened_pair(tmp_path))
    victim, survivor = "cf1", "cf2"
    children = {r.id: lab.start_robot(r.id) for r in lab.fleet.robots}
    lab.watch.wait(lambda: all(_airborne(lab, r.id) for r in lab.fleet.robots), 60, "both drones airborne")
    time.sleep(3.0)  # mid-flight, heading for the crossing
    os.kill(children[victim].pid, signal.SIGKILL)
    lab.watch.wait(lambda: lab.watch.mode(survivor) == "landed", 90, f"{survivor} landed")
    status = lab.watch.last_status(survivor)
    assert status.goal_reached
    truths = lab.watch.truth_history()
    ids = truths[0].ids
    a, b = ids.index(victim), ids.index(survivor)
    radii = truths[0].radii
    separation = min(float(np.linalg.norm(t.positions[a] - t.positions[b])) for t in truths)
    assert separation > radii[a] + radii[b], f"the survivor came within {separation:.3f} m of the dead drone"


def test_hostile_messages_are_rejected_and_flight_goes_on(lab_factory, tmp_path):
    lab = lab_factory(shortened_pair(tmp_path))
    lab.start_robot("cf1")
    lab.watch.wait(lambda: _airborne(lab, "cf1"), 60, "cf1 airborne")
    rng = random.Random(7)
    name = lab.fleet.name
    now = time.time()
    forged = [
        (keys.plan(name, "cf2"), wire.encode(wire.Pose(body="cf2", t=now, position=(1.0, 1.0, 1.0)))),
        (keys.mocap(name, "cf1"), wire.encode(wire.Pose(body="cf2", t=now, position=(5.0, 5.0, 1.0)))),
        (keys.command(name, "cf1", "x"), wire.encode(wire.Command(target="all", action="estop", sender="x", t=now))),
    ]
    for _ in range(300):
        for key in (keys.plan(name, "cf2"), keys.mocap(name, "cf1"), keys.command(name, "cf1", "x")):
            lab.transport.publish_raw(key, rng.randbytes(rng.randint(0, 200)))
    for key, payload in forged:
        lab.transport.publish_raw(key, payload)
    time.sleep(1.5)
    status = lab.watch.last_status("cf1")
    assert status.mode in ("flying", "taking_off", "landing")
    assert sum(status.rejected.values()) >= 900
    assert status.rejected.get("key_mismatch", 0) >= 2 and status.rejected.get("type", 0) >= 1
    lab.watch.wait(lambda: lab.watch.mode("cf1") == "landed", 90, "cf1 landed")
    assert lab.watch.last_status("cf1").goal_reached


def test_own_mocap_dropout_holds_then_lands(lab_factory, tmp_path):
    # Once cf2 flies, the lab stops seeing it for good (an occluded marker set). Ordered on
    # the lab's control port rather than at a fixed lab time: how long a robot takes to come
    # up (its tables, its planning worker) varies with the machine, and a drone that never
    # saw itself rightly stays on its pad.
    control_port = free_udp_ports(1)[0]
    lab = lab_factory(shortened_pair(tmp_path, append=f"\n[sim]\ncontrol_port = {control_port}\n"))
    lab.start_robot("cf2")
    lab.watch.wait(lambda: lab.watch.mode("cf2") == "flying"
                   and lab.watch.truth_position("cf2")[2] > 0.5, 90, "cf2 flying")
    control.send(control_port, {"op": "occlude", "body": "cf2", "for_s": 1000.0})
    lab.watch.wait(lambda: lab.watch.mode("cf2") == "holding", 30, "cf2 holding")
    at_hold = lab.watch.truth_position("cf2").copy()
    blind_from = time.monotonic()
    # A landing that began blind ends grounded: it would fly on once the mocap is back (docs/safety.md).
    lab.watch.wait(lambda: lab.watch.mode("cf2") == "grounded", 60, "cf2 landed on its onboard estimator")
    blind_s = time.monotonic() - blind_from
    status = lab.watch.last_status("cf2")
    assert not status.goal_reached and status.detail.startswith("landed on the onboard estimator"), status.detail
    final = lab.watch.truth_position("cf2")
    assert final[2] < 0.1
    # Blind, the IMU cannot feel the wind's velocity term: the drone may drift d_v per second,
    # which is what its published standing plan promises peers (robot/fastrack/latency.py).
    robot_type = lab.fleet.robot_type("cf2")
    bound = 0.3 + robot_type.disturbance_velocity_mps * (blind_s + 1.0)
    drift = float(np.linalg.norm(final[:2] - at_hold[:2]))
    assert drift < bound, f"drifted {drift:.2f} m in {blind_s:.1f} s blind (bound {bound:.2f} m)"
