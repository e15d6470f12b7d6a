"""``scaffold mocap --system mock`` as its own OS process, seen the way a robot process sees the lab.

The lab publishes ``wire.Pose`` (source "sim") on ``keys.mocap(fleet, id)`` through
``Transport.publish``; a robot subscribes with ``Transport.subscribe(keys.mocap_all(fleet), ...,
expected=wire.Pose)``. These tests hold the bridge to exactly that: same key layout, same
message type, the same bytes for the same content.
"""

import signal
import subprocess
import sys
import time
from collections import defaultdict

import msgpack
import numpy as np
import pytest

from scaffold_agents.mocap.status import decode_status, status_key
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh, parse_fleet
from scaffold_agents.runtime.net import free_port
from tests.punctuality import PunctualityProbe
from scaffold_agents.runtime.transport import Transport
from tests.mocap.conftest import Inbox, wait_for
from tests.mocap.fleets import fleet_text

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions

IDS = ["cf1", "cf2", "h1"]


def bridge_command(fleet_path, endpoint, *extra):
    return [sys.executable, "-m", "scaffold_agents.cli", "mocap", "--fleet", str(fleet_path), "--system", "mock",
            "--connect", endpoint, "--status-period", "0.5", *extra]


@pytest.fixture
def observer():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    transport = Transport.open(Zenoh(mode="peer"), listen=[endpoint])
    poses, raw = Inbox(), Inbox()
    transport.subscribe(keys.mocap_all("lab"), poses, expected=wire.Pose)
    transport.session.declare_subscriber(
        "scaffold/lab/**", lambda s: raw((str(s.key_expr), s.payload.to_bytes(), time.time())))
    yield endpoint, transport, poses, raw
    transport.close()


def test_mock_system_serves_every_robot_and_human_as_the_lab_does(spawn, tmp_path, observer):
    endpoint, transport, poses, raw = observer
    fleet_path = tmp_path / "fleet.toml"
    fleet_path.write_text(fleet_text())
    fleet = parse_fleet(fleet_text())
    child = spawn(bridge_command(fleet_path, endpoint), stderr=subprocess.PIPE, text=True)
    with PunctualityProbe(0.01) as probe:  # a stalled machine delays delivery, not the stamps
        assert wait_for(lambda: len({r.message.body for r in poses.snapshot()}) == 3 and len(poses) >= 3 * 150,
                        timeout=30), child.poll()
    child.send_signal(signal.SIGTERM)
    _, stderr = child.communicate(timeout=10)
    assert child.returncode == 0, stderr
    assert "mocap mock@- streaming" in stderr

    received = defaultdict(list)
    for r in poses.snapshot():
        received[r.message.body].append(r)
    assert sorted(received) == IDS
    starts = {r.id: r.start for r in fleet.robots} | {h.id: (*h.start, 0.0) for h in fleet.humans}
    for body, items in received.items():
        assert all(r.key == keys.mocap("lab", body) for r in items)
        assert [r.message.seq for r in items] == list(range(len(items)))
        for r in items:
            m = r.message
            assert m.position == pytest.approx(starts[body], abs=1e-6)
            assert m.orientation == (0.0, 0.0, 0.0, 1.0) and m.velocity == (0.0, 0.0, 0.0)
            assert m.source == "mock"
            # stamped at the frame: never from the future, and fresh once zenoh's route is up (the
            # first second's samples can arrive in one burst: 284 ms late once, on a punctual machine)
            assert 0.0 <= r.received_at - m.t
            if m.t > items[0].message.t + 1.0:
                assert r.received_at - m.t < 0.25 + probe.result.late_max_ms / 1e3, probe.result
        rate = 1 / np.median(np.diff([r.message.t for r in items]))
        assert 60 < rate <= 101
    assert transport.rejections.total == 0

    # Byte for byte the lab's message: the payload is what wire.encode makes of the decoded Pose,
    # and with the lab's source it is exactly the Pose the lab would send.
    mocap_samples = [(k, p) for k, p, _ in raw.snapshot() if k.startswith("scaffold/lab/mocap/")]
    assert {k for k, _ in mocap_samples} == {keys.mocap("lab", i) for i in IDS}
    for key, payload in mocap_samples[:300]:
        pose = wire.decode(payload, expected=wire.Pose)
        assert keys.payload_matches_key(keys.parse(key), pose) is None
        assert wire.encode(pose) == payload
        lab_pose = wire.Pose(body=pose.body, t=pose.t, position=pose.position, orientation=pose.orientation,
                             velocity=pose.velocity, seq=pose.seq, source="sim")
        assert wire.encode(lab_pose) == payload.replace(msgpack.packb("mock"), msgpack.packb("sim"))
        envelope = msgpack.unpackb(payload)
        assert list(envelope) == ["v", "type", "body"] and envelope["type"] == "pose"
        assert list(envelope["body"]) == list(wire.Pose.model_fields)

    reports = [decode_status(p) for k, p, _ in raw.snapshot() if k == status_key("lab")]
    streaming = [s for s in reports if s.state == "streaming"]
    assert streaming and streaming[-1].bodies_tracked == IDS
    assert reports[-1].state == "stopped"


def test_names_are_mapped_and_unknown_bodies_never_published(spawn, tmp_path, observer):
    endpoint, transport, poses, raw = observer
    fleet_path = tmp_path / "fleet.toml"
    fleet_path.write_text(fleet_text())
    bodies = "cf1(1,1,0,1,0,0,0);Drone01(2,3,1,1,0,0,0);h1(4,0.4,0,1,0,0,0);cf2(9,9,9,1,0,0,0);wand(0,0,0,1,0,0,0)"
    child = spawn(bridge_command(fleet_path, endpoint, "--option", f"rigid_bodies={bodies}", "--map", "Drone01=cf2",
                                 "--duration", "2.5"), stderr=subprocess.PIPE, text=True)
    _, stderr = child.communicate(timeout=30)
    assert child.returncode == 0, stderr
    assert "rigid body 'wand' unknown" in stderr
    mocap_keys = {k for k, _, _ in raw.snapshot() if k.startswith("scaffold/lab/mocap/")}
    assert mocap_keys == {keys.mocap("lab", i) for i in IDS}
    cf2 = [r.message for r in poses.snapshot() if r.message.body == "cf2"]
    assert cf2 and all(m.position == pytest.approx((2.0, 3.0, 1.0)) for m in cf2)  # from Drone01
    final = [decode_status(p) for k, p, _ in raw.snapshot() if k == status_key("lab")][-1]
    assert set(final.unknown_bodies) == {"wand", "cf2"} and final.unknown_bodies["wand"] > 100


@pytest.mark.parametrize("args, message", [
    (["--system", "vicon"], "--system vicon needs --host"),
    (["--system", "nokov", "--host", "10.0.0.1", "--duration", "5"], "built without the 'nokov' backend"),
    (["--system", "mock", "--map", "wand=cf9"], "'cf9' is not a robot or human"),
    (["--system", "vicon", "--host", "10.0.0.1", "--option", "port=80"], "vicon does not read it"),
    (["--system", "mock", "--origin", "1,2"], "expected three numbers"),
])
def test_bad_input_is_one_clear_line(tmp_path, args, message):
    fleet_path = tmp_path / "fleet.toml"
    fleet_path.write_text(fleet_text())
    proc = subprocess.run([sys.executable, "-m", "scaffold_agents.cli", "mocap", "--fleet", str(fleet_path), *args,
                           "--quiet"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("scaffold mocap: error:") and message in last, proc.stderr
    assert "Traceback" not in proc.stderr
