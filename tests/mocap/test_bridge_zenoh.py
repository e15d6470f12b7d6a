"""The bridge in-process, over two real zenoh sessions, with the package's mock backend.

The scripted backends wrap the real mock: they only decide when its frames stop, when it raises,
or which bodies it hides, the way a real system's link or tracking fails.
"""

import logging
import threading
import time
from collections import defaultdict

import msgpack
import numpy as np
import pytest

from scaffold_agents.mocap.bridge import EXIT_STUCK
from scaffold_agents.mocap.status import decode_status, status_key
from scaffold_agents.runtime import keys, wire
from tests.mocap.conftest import Inbox, wait_for

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions

IDS = ["cf1", "cf2", "h1"]


def observe(observer, fleet_name="lab"):
    """Poses through Transport.subscribe (as a robot gets them) and every raw sample of the fleet."""
    poses, raw = Inbox(), Inbox()
    observer.subscribe(keys.mocap_all(fleet_name), poses, expected=wire.Pose)
    observer.session.declare_subscriber(
        f"scaffold/{fleet_name}/**", lambda s: raw((str(s.key_expr), s.payload.to_bytes(), time.time())))
    time.sleep(0.3)  # let the subscriptions' interest reach the bridge's session
    return poses, raw


def statuses(raw, fleet_name="lab"):
    key = status_key(fleet_name)
    return [(decode_status(payload), at) for k, payload, at in raw.snapshot() if k == key]


def by_body(received):
    out = defaultdict(list)
    for r in received:
        out[r.message.body].append(r)
    return out


def test_poses_arrive_on_the_fleet_keys_with_ids_times_and_rate(fleet, link, run_bridge, backends):
    bridge_side, observer = link
    poses, raw = observe(observer)
    backend = backends(fleet, extra="wand(0,0,0,1,0,0,0);Drone 7(1,1,1,1,0,0,0)")
    bridge, stop, thread, result = run_bridge(fleet, bridge_side, lambda: backend, latency_s=0.004)
    assert wait_for(lambda: len(poses) >= 3 * 150, timeout=20)
    stop.set()
    thread.join(timeout=5)
    assert result["code"] == 0
    time.sleep(0.2)

    received = by_body(poses.snapshot())
    assert sorted(received) == IDS
    published_frames = bridge.processor.counters.published_frames
    for body, items in received.items():
        assert all(r.key == keys.mocap("lab", body) and r.parsed.name == body for r in items)
        seqs = [r.message.seq for r in items]
        assert seqs == list(range(len(seqs)))  # every Pose of every published frame arrived, in order
        assert len(items) == published_frames
        t = np.array([r.message.t for r in items])
        ages = np.array([r.received_at - r.message.t for r in items])
        # t = the frame's arrival minus the declared 4 ms: never younger than that, and not much older.
        assert ages.min() >= 0.004
        assert np.median(ages) < 0.004 + 0.010
        period = np.median(np.diff(t))
        assert 1 / period == pytest.approx(bridge.processor.clock.period_s ** -1, rel=0.05)
        assert 60 < 1 / period <= 101  # the mock's 100 Hz (it sleeps 10 ms per frame, plus its own overhead)
        start = fleet.robot(body).start if body != "h1" else (*fleet.humans[0].start, 0.0)
        assert items[-1].message.position == pytest.approx(start, abs=1e-6)
        assert items[-1].message.source == "mock"
    assert observer.rejections.total == 0

    # Unknown bodies never reach a key; the status counts them.
    mocap_keys = {k for k, _, _ in raw.snapshot() if k.startswith("scaffold/lab/mocap/")}
    assert mocap_keys == {keys.mocap("lab", i) for i in IDS}
    reports = [s for s, _ in statuses(raw)]
    streaming = [s for s in reports if s.state == "streaming"]
    assert streaming, [s.state for s in reports]
    last = streaming[-1]
    assert last.bodies_tracked == IDS and last.bodies_lost == [] and last.bodies_never_seen == []
    assert last.unknown_bodies["wand"] > 0 and last.unknown_bodies["Drone 7"] > 0
    assert 40 < last.frame_rate_hz <= 101
    assert last.capture_latency_ms == pytest.approx(4.0)
    assert last.age_p50_ms >= 4.0
    assert reports[-1].state == "stopped"


def test_a_stopped_backend_is_detected_reported_and_reconnected(fleet, link, run_bridge, backends, caplog):
    bridge_side, observer = link
    poses, raw = observe(observer)
    first = backends(fleet, stop_after=60)  # then blocks inside waitForNextFrame, like a dead server
    second = backends(fleet)
    connects: list[float] = []

    def connect():
        connects.append(time.time())
        return first if len(connects) == 1 else second

    with caplog.at_level(logging.INFO, logger="scaffold.mocap"):
        run_bridge(fleet, bridge_side, connect, frame_timeout_s=0.4, backoff_initial_s=0.1)
        assert first.stopped.wait(10)
        stopped_at = first.last_frame_wall
        assert wait_for(lambda: any(s.state == "stalled" for s, _ in statuses(raw)), timeout=5)
        assert wait_for(lambda: len(connects) == 2 and any(r.message.t > connects[1] for r in poses.snapshot()),
                        timeout=10)
        assert wait_for(lambda: any(s.state == "streaming" and s.reconnects == 1 for s, _ in statuses(raw)),
                        timeout=5)

    reports = statuses(raw)
    stalled, stalled_at = next((s, at) for s, at in reports if s.state == "stalled")
    assert stalled.bodies_lost == IDS and stalled.bodies_tracked == []
    assert "no frame with a body" in stalled.detail
    assert stalled_at - stopped_at < 0.4 + 0.2 + 0.5  # timeout + one status period + slack
    items = poses.snapshot()
    # Never stale: every Pose reached us within moments of its capture; none was published
    # between the last real frame and the new connection (nothing frozen, nothing replayed).
    # Stale would be the 0.4 s stall or more; a fresh-clone run once delivered one pose 0.31 s late.
    assert max(r.received_at - r.message.t for r in items) < 0.35
    assert not [r for r in items if stopped_at + 1e-3 < r.message.t < connects[1]]
    assert not [r for r in items if stopped_at + 0.05 < r.received_at < connects[1]]  # not even with old stamps
    for body, records in by_body(items).items():
        seqs = [r.message.seq for r in records]
        assert seqs == list(range(len(seqs)))  # numbering continues across the reconnection
    messages = " | ".join(r.getMessage() for r in caplog.records)
    assert "no frame with a body" in messages and "lost" in messages


def test_backend_errors_reconnect_with_exponential_backoff(fleet, link, run_bridge, backends):
    bridge_side, observer = link
    poses, raw = observe(observer)
    attempts: list[float] = []
    final = backends(fleet)

    def connect():
        attempts.append(time.monotonic())
        if len(attempts) == 1:
            return backends(fleet, raise_after=40)
        if len(attempts) in (2, 3):
            raise RuntimeError("Error connecting QTM on address: 10.0.0.9:22222")
        return final

    run_bridge(fleet, bridge_side, connect, backoff_initial_s=0.1, backoff_max_s=2.0)
    assert wait_for(lambda: len(attempts) >= 4 and final.frames > 30, timeout=15)
    d23, d34 = attempts[2] - attempts[1], attempts[3] - attempts[2]
    assert 0.2 <= d23 < 0.2 + 0.5  # the schedule doubles: 0.1 (after the raise), 0.2, 0.4 s
    assert 0.4 <= d34 < 0.4 + 0.5
    assert wait_for(lambda: any(s.state == "streaming" and s.reconnects == 3 for s, _ in statuses(raw)), timeout=5)
    assert any("Error connecting QTM" in s.detail for s, _ in statuses(raw))


def test_a_vanished_body_is_reported_and_not_frozen(fleet, link, run_bridge, backends, caplog):
    bridge_side, observer = link
    poses, raw = observe(observer)
    backend = backends(fleet)
    with caplog.at_level(logging.INFO, logger="scaffold.mocap"):
        run_bridge(fleet, bridge_side, lambda: backend, lost_after_s=0.1)
        assert wait_for(lambda: sum(r.message.body == "cf2" for r in poses.snapshot()) > 20, timeout=10)
        backend.hidden.add("cf2")
        hidden_at = time.time()
        assert wait_for(lambda: any(s.bodies_lost == ["cf2"] for s, _ in statuses(raw)), timeout=5)
        time.sleep(0.3)
        backend.hidden.clear()
        shown_at = time.time()
        assert wait_for(lambda: any(r.message.body == "cf2" and r.message.t > shown_at for r in poses.snapshot()),
                        timeout=5)
        time.sleep(0.5)
    items = by_body(poses.snapshot())
    assert not [r for r in items["cf2"] if hidden_at + 0.015 < r.message.t < shown_at]
    assert not [r for r in items["cf2"] if hidden_at + 0.05 < r.received_at < shown_at]  # nor old ones resent
    cf1_during = [r for r in items["cf1"] if hidden_at + 0.015 < r.message.t < shown_at]
    assert len(cf1_during) > 0.5 * 100 * (shown_at - hidden_at - 0.015) * 0.6  # the others carry on
    assert [r.message.seq for r in items["cf2"]] == list(range(len(items["cf2"])))
    lost = next(s for s, _ in statuses(raw) if s.bodies_lost == ["cf2"])
    assert lost.bodies_tracked == ["cf1", "h1"]
    assert statuses(raw)[-1][0].bodies_lost == []
    messages = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("cf2 lost") for m in messages) and any(m.startswith("cf2 back") for m in messages)


def test_connections_that_never_return_end_the_bridge_for_a_restart(fleet, link, run_bridge):
    bridge_side, observer = link
    _, raw = observe(observer)
    blocked: list[threading.Event] = []

    def connect():
        gate = threading.Event()
        blocked.append(gate)
        gate.wait(30)  # a connect() that never answers (NatNet's first reply lost, say)
        raise RuntimeError("released at teardown")

    try:
        bridge, stop, thread, result = run_bridge(fleet, bridge_side, connect, connect_timeout_s=0.2,
                                                  backoff_initial_s=0.05, max_stuck_calls=3)
        thread.join(timeout=10)
        assert result.get("code") == EXIT_STUCK
        assert len(blocked) == 3
        assert any("no connection after 0.2 s" in s.detail for s, _ in statuses(raw))
        assert all(s.state in ("connecting", "stopped") for s, _ in statuses(raw))
    finally:
        for gate in blocked:
            gate.set()


def test_bridge_and_simulated_lab_send_the_same_bytes_on_the_same_keys(fleet, link, run_bridge, backends):
    """A robot cannot tell the bridge from the lab except by ``source``: same key, same encoding."""
    from scaffold_agents.sim.mocap import MocapFrame
    from scaffold_agents.sim.sink import ZenohSink

    bridge_side, observer = link
    poses, raw = observe(observer)
    backend = backends(fleet)
    bridge, stop, thread, _ = run_bridge(fleet, bridge_side, lambda: backend)
    assert wait_for(lambda: len(poses) >= 30, timeout=10)
    stop.set()
    thread.join(timeout=5)
    time.sleep(0.2)
    from_bridge = {}
    for key, payload, _ in raw.snapshot():
        if key.startswith("scaffold/lab/mocap/"):
            from_bridge[key] = payload  # the last one per key
    n_bridge = len(poses)

    # The lab's own publisher, given exactly the bridge's last Pose of each body.
    sink = ZenohSink(bridge_side, fleet)
    last = {}
    for key, payload in from_bridge.items():
        pose = wire.decode(payload, expected=wire.Pose)
        last[pose.body] = (key, payload)
        sink.mocap(MocapFrame(
            time=pose.t, frame_number=0, body_ids=(pose.body,), positions=np.array([pose.position]),
            quaternions=np.array([pose.orientation]), velocities=np.array([pose.velocity]),
            sequence=np.array([pose.seq]),
        ))
    assert wait_for(lambda: len(poses) == n_bridge + 3, timeout=5)
    from_lab = [(k, p) for k, p, _ in raw.snapshot() if k.startswith("scaffold/lab/mocap/")][-3:]
    for key, payload in from_lab:
        pose = wire.decode(payload, expected=wire.Pose)
        bridge_key, bridge_payload = last[pose.body]
        assert key == bridge_key == keys.mocap("lab", pose.body)
        assert payload == bridge_payload.replace(msgpack.packb("mock"), msgpack.packb("sim"))
    # And through the robot's own subscription both arrive as equal Poses but for the source.
    robot_view = poses.snapshot()
    for lab_pose in (r.message for r in robot_view[-3:]):
        twin = next(r.message for r in reversed(robot_view[:-3]) if r.message.body == lab_pose.body)
        assert lab_pose.source == "sim" and twin.source == "mock"
        assert lab_pose.model_copy(update={"source": "mock"}) == twin
    assert observer.rejections.total == 0


def test_a_system_whose_stuck_call_spins_exits_at_once_for_a_restart(fleet, link, run_bridge, backends):
    # vicon: waitForNextFrame() loops on GetFrame() when the server is gone; one stuck call is one core.
    bridge_side, _ = link
    backend = backends(fleet, stop_after=40)
    bridge, stop, thread, result = run_bridge(fleet, bridge_side, lambda: backend, frame_timeout_s=0.3,
                                              max_stuck_calls=1)
    thread.join(timeout=10)
    assert result.get("code") == EXIT_STUCK
    assert bridge.connect_calls == 1


def test_an_exclusive_system_reopens_only_after_the_old_call_returned(fleet, link, run_bridge, backends):
    # vrpn: the library keeps one static instance; two live connections would cross their data.
    bridge_side, observer = link
    poses, raw = observe(observer)
    first = backends(fleet, stop_after=40)
    second = backends(fleet)
    calls = []

    def connect():
        calls.append(time.time())
        return first if len(calls) == 1 else second

    run_bridge(fleet, bridge_side, connect, frame_timeout_s=0.3, backoff_initial_s=0.05, exclusive=True)
    assert first.stopped.wait(10)
    time.sleep(1.0)
    assert len(calls) == 1  # the old call is still out: no second connection
    released = time.time()
    first.release.set()
    assert wait_for(lambda: len(calls) == 2 and second.frames > 20, timeout=5)
    assert calls[1] >= released
