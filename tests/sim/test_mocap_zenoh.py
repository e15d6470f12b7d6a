"""Mocap and ground truth from the simulated lab, received over Zenoh as a robot process would."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from scaffold_agents.sim.sink import ZenohSink
from tests.punctuality import PunctualityProbe
from tests.sim.conftest import make_fleet, wait_until

pytestmark = [pytest.mark.timeout(60), pytest.mark.process]

PEER = Zenoh(mode="peer")


class Inbox:
    def __init__(self) -> None:
        self.items: list = []
        self.lock = threading.Lock()

    def __call__(self, received) -> None:
        with self.lock:
            self.items.append(received)

    def snapshot(self) -> list:
        with self.lock:
            return list(self.items)


@pytest.fixture
def zenoh_lab(lab_factory):
    """A lab publishing on a peer session, and an observer session connected to it."""
    sessions = []

    def start(fleet, **kwargs):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        sink = ZenohSink(Transport.open(PEER, listen=[endpoint]), fleet)
        observer = Transport.open(PEER, connect=[endpoint])
        sessions.append(observer)
        poses, truths = Inbox(), Inbox()
        observer.subscribe(keys.mocap_all(fleet.name), poses, expected=wire.Pose)
        observer.subscribe(keys.truth_all(fleet.name), truths, expected=wire.Truth)
        lab = lab_factory(fleet, sink=sink, **kwargs)
        return lab, observer, poses, truths

    yield start
    for session in sessions:
        session.close()


def test_mocap_arrives_on_zenoh_at_the_configured_rate(zenoh_lab):
    fleet = make_fleet(2, extra="[mocap]\nrate_hz = 100.0\nnoise_m = 0.002\nlatency_s = 0.004\n")
    lab, observer, poses, truths = zenoh_lab(fleet)
    assert wait_until(lambda: len(poses.snapshot()) > 50, 10.0)
    time.sleep(0.3)  # past the first, possibly partial, frames
    with PunctualityProbe(0.01) as probe:  # what this machine adds to every hop's wake-up
        t_begin = time.time()
        time.sleep(3.0)
        t_end = time.time()
    received = [r for r in poses.snapshot() if t_begin <= r.received_at < t_end]
    for robot in fleet.robots:
        mine = [r for r in received if r.message.body == robot.id]
        rate = len(mine) / (t_end - t_begin)
        assert rate == pytest.approx(100.0, rel=0.03), f"{robot.id}: {rate:.1f} Hz"
        stamps = np.array([r.message.t for r in mine])
        assert np.allclose(np.diff(stamps), 0.01, atol=1e-6)  # capture times on the frame grid
        ages = np.array([r.received_at - r.message.t for r in mine])
        # the configured latency, plus transport (a few wake-ups, each as late as the machine makes it)
        assert 0.004 - 0.0005 <= np.median(ages) <= 0.004 + 0.003 + probe.result.late_p99_ms / 1e3, probe.result
        assert np.percentile(ages, 95) < 0.020 + probe.result.late_p99_ms / 1e3, probe.result
        positions = np.array([r.message.position for r in mine])
        assert np.allclose(positions.mean(axis=0), robot.start, atol=0.001)
        assert np.std(positions[:, 0]) == pytest.approx(0.002, rel=0.15)  # the configured noise
        seqs = np.array([r.message.seq for r in mine])
        assert np.all(np.diff(seqs) == 1)
        assert all(r.message.source == "sim" for r in mine)
        assert np.allclose([r.message.orientation for r in mine], [0.0, 0.0, 0.0, 1.0])
    assert observer.rejections.total == 0

    truth = [r.message for r in truths.snapshot() if t_begin <= r.received_at < t_end]
    assert len(truth) / (t_end - t_begin) == pytest.approx(fleet.sim.truth_rate_hz, rel=0.05)
    last = truth[-1]
    assert last.ids[:2] == ["cf1", "cf2"] and last.kinds[:2] == ["robot", "robot"]
    assert np.allclose(last.positions[:2], [r.start for r in fleet.robots], atol=1e-9)
    assert list(last.radii[:2]) == [r.body_radius_m for r in fleet.robots]
    assert last.motors_on[:2] == [False, False]


def test_mocap_dropouts_and_flying_pose(zenoh_lab, links):
    fleet = make_fleet(1, extra="[mocap]\nrate_hz = 50.0\ndropout_probability = 0.2\nnoise_m = 0.0\n"
                                 "[sim]\ndisturbance_scale = 0.0\n")
    lab, observer, poses, truths = zenoh_lab(fleet)
    cf = links(fleet.robots[0].uri).cf
    cf.high_level_commander.takeoff(0.8, 2.0)
    time.sleep(2.6)
    t_begin = time.time()
    time.sleep(2.5)
    t_end = time.time()
    mine = [r.message for r in poses.snapshot() if t_begin <= r.received_at < t_end]
    rate = len(mine) / (t_end - t_begin)
    assert rate == pytest.approx(50.0 * 0.8, rel=0.12)
    truth = [r.message for r in truths.snapshot() if t_begin <= r.received_at < t_end]
    assert all(t.motors_on[0] for t in truth)
    # Without noise the pose is the truth at its capture time.
    by_time = {round(t.t, 4): t.positions[0] for t in truth}
    matched = [(p, by_time[round(p.t, 4)]) for p in mine if round(p.t, 4) in by_time]
    assert len(matched) > 20
    for pose, true in matched:
        np.testing.assert_allclose(pose.position, true, atol=1e-9)
    zs = np.array([p.position[2] for p in mine])
    assert np.all(np.abs(zs - 0.8) < 0.03), (zs.min(), zs.max())


def test_scheduled_occlusion_hides_one_body_for_its_window(zenoh_lab):
    fleet = make_fleet(2, extra="[mocap]\nrate_hz = 100.0\n[[mocap.occlusions]]\nbody = \"cf2\"\n"
                                 "start_s = 1.0\nduration_s = 1.0\n")
    lab, observer, poses, truths = zenoh_lab(fleet)
    t0 = lab.started_at
    assert wait_until(lambda: any(r.message.t > t0 + 2.5 for r in poses.snapshot()), 10.0)
    cf2 = np.array([r.message.t - t0 for r in poses.snapshot() if r.message.body == "cf2"])
    cf1 = np.array([r.message.t - t0 for r in poses.snapshot() if r.message.body == "cf1"])
    assert not np.any((cf2 >= 1.0 + 1e-6) & (cf2 < 2.0 - 1e-6))
    assert np.any(cf2 < 1.0) and np.any(cf2 >= 2.0)
    assert np.sum((cf1 >= 1.0) & (cf1 < 2.0)) >= 95  # the other body is still seen
