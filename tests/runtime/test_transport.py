import logging
import random
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Impairment, Transport
from tests.punctuality import PunctualityProbe
from tests.runtime.messages import examples
from tests.util import Inbox, wait_for

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions

PEER = Zenoh(mode="peer")




@pytest.fixture
def pair():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    a = Transport.open(PEER, listen=[endpoint])
    b = Transport.open(PEER, connect=[endpoint])
    yield a, b
    b.close()
    a.close()




def test_two_os_processes_exchange_poses(spawn):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    inbox = Inbox()
    with Transport.open(PEER, listen=[endpoint]) as transport:
        transport.subscribe(keys.mocap_all("bench"), inbox)
        child = spawn([sys.executable, "-m", "scaffold_agents.bench.pose_stream", "--connect", endpoint,
                       "--rate", "200", "--count", "200"])
        assert child.wait(timeout=30) == 0
        assert wait_for(lambda: len(inbox) == 200, timeout=5)
    seqs = [r.message.seq for r in inbox.items]
    assert seqs == list(range(200))
    assert all(r.parsed.name == "cf1" and r.source_timestamp is not None for r in inbox.items)
    assert transport.rejections.total == 0


def test_every_message_type_crosses(pair):
    a, b = pair
    inbox = Inbox()
    b.subscribe(keys.everything("lab"), inbox)
    time.sleep(0.3)
    sent = examples()
    for message in sent:
        key = keys.key_for("lab", message)
        a.publish(key, message)
    assert wait_for(lambda: len(inbox) == len(sent))
    assert [r.message for r in inbox.items] == sent


def test_key_payload_mismatch_rejected(pair):
    a, b = pair
    inbox = Inbox()
    b.subscribe(keys.everything("lab"), inbox)
    time.sleep(0.3)
    pose, plan = examples()[0], examples()[1]
    a.publish(keys.mocap("lab", "cf9"), pose)  # pose names cf1
    a.publish(keys.plan("lab", "cf1"), plan)  # plan names cf2
    a.publish(keys.status("lab", "cf2"), plan)  # a plan on a status key
    a.publish(keys.command("lab", "cf3", "operator"), examples()[3])  # command for all on cf3's key
    a.publish(keys.command("lab", "all", "mallory"), examples()[3])  # sent by "operator" on mallory's key
    a.publish("scaffold/lab/robot/cf1/teleport", pose)  # not a fleet key
    a.publish("scaffold/lab/cmd/all", examples()[3])  # a command without its sender in the key
    assert wait_for(lambda: b.rejections.total == 7)
    assert len(inbox) == 0
    counts = b.rejections.snapshot()
    assert counts == {"key_mismatch": 3, "type": 1, "key": 2, "forged_sender": 1}, counts


def _hostile_payloads(n: int, seed: int = 1) -> list[bytes]:
    rng = random.Random(seed)
    originals = [wire.encode(m) for m in examples()]
    out = []
    while len(out) < n:
        if rng.random() < 0.3:
            payload = rng.randbytes(rng.randint(0, 300))
        else:
            buf = bytearray(rng.choice(originals))
            for _ in range(rng.randint(1, 6)):
                i = rng.randrange(len(buf))
                buf[i] = rng.randrange(256)
            payload = bytes(buf)
        try:
            wire.decode(payload)
        except wire.DecodeError:
            out.append(payload)  # keep only payloads the decoder must reject
    return out


def test_ten_thousand_hostile_payloads_on_a_live_subscription(pair, caplog):
    a, b = pair
    inbox = Inbox()
    errors = []
    b.subscribe(keys.everything("lab"), inbox)
    time.sleep(0.3)
    payloads = _hostile_payloads(10_000)
    key_names = [keys.mocap("lab", "cf1"), keys.plan("lab", "cf2"), keys.command("lab", "all", "operator"), keys.truth("lab")]
    with caplog.at_level(logging.WARNING, logger="scaffold.transport"):
        for i, payload in enumerate(payloads):
            a.publish_raw(key_names[i % len(key_names)], payload)
        assert wait_for(lambda: b.rejections.total >= len(payloads), timeout=60)
        time.sleep(0.2)
        # Still alive and delivering after the storm.
        a.publish(keys.mocap("lab", "cf1"), examples()[0])
        assert wait_for(lambda: len(inbox) == 1)
    assert b.rejections.total == len(payloads)
    assert not errors
    # Rate-limited: a handful of lines per reason, not ten thousand.
    assert len(caplog.records) <= 3 * len(wire.DECODE_REASONS)


def test_a_rejected_sample_does_not_take_a_valid_ones_rate_slot(pair):
    """Decode and check before the rate limit: garbage on cf1's key must not shut out cf1's pose just after it."""
    a, b = pair
    inbox = Inbox()
    b.subscribe(keys.mocap_all("lab"), inbox, expected=wire.Pose, min_interval_s=5.0)
    time.sleep(0.3)
    a.publish_raw(keys.mocap("lab", "cf1"), b"\x93not a pose")
    assert wait_for(lambda: b.rejections.total == 1)
    a.publish(keys.mocap("lab", "cf1"), examples()[0])
    assert wait_for(lambda: len(inbox) == 1, timeout=5)
    assert b.rejections.snapshot() == {"msgpack": 1}


def test_handler_exception_is_contained(pair):
    a, b = pair
    calls = []

    def bad_handler(received):
        calls.append(received)
        raise RuntimeError("boom")

    b.subscribe(keys.mocap_all("lab"), bad_handler)
    time.sleep(0.3)
    for _ in range(3):
        a.publish(keys.mocap("lab", "cf1"), examples()[0])
    assert wait_for(lambda: len(calls) == 3)
    assert b.rejections.snapshot().get("handler") == 3


def test_delay_injection_is_measured_in_band(pair):
    a, b = pair
    delays, arrivals, held_at = [], {}, {}
    lock = threading.Lock()

    def on_pose(received):
        with lock:
            delays.append(received.received_at - received.message.t)
            held_at[received.message.seq] = received.received_at

    def on_arrival(received):  # the same samples, unimpaired: when each reached the subscriber
        with lock:
            arrivals[received.message.seq] = received.received_at

    b.subscribe(keys.mocap_all("lab"), on_arrival)
    b.subscribe(keys.mocap_all("lab"), on_pose, impairment=Impairment(delay_s=0.050, jitter_s=0.010, seed=3))
    time.sleep(0.3)
    # The delay line's thread wakes as late as this machine wakes a sleeping thread.
    with PunctualityProbe(0.005) as probe:
        for seq in range(200):
            a.publish(keys.mocap("lab", "cf1"), wire.Pose(body="cf1", t=time.time(), position=(0.0, 0.0, 0.0), seq=seq))
            time.sleep(0.005)
        assert wait_for(lambda: len(delays) == 200 and len(arrivals) == 200)
    ms = np.array(delays) * 1e3
    held_ms = np.array([held_at[seq] - arrivals[seq] for seq in range(200)]) * 1e3
    assert ms.min() >= 40.0  # never early, end to end
    # The twin's callback may run late too, by as much as this machine wakes a thread late
    # (fresh clone 2026-12-21: 38.0 ms); "never early" itself is the end-to-end check above.
    assert held_ms.min() >= 40.0 - 1.0 - probe.result.late_max_ms, (held_ms.min(), probe.result)
    # Late by no more than the machine made a sleeping thread late. A stall need not hit the
    # probe and the delay line at once: on a disturbed machine (steal 21 %, CI 2026-12-21) the
    # line released 18 ms late against the probe's worst 9.9 ms, so there it gets twice that.
    machine = probe.result
    late_allowed = machine.late_max_ms * (2.0 if machine.disturbed else 1.0)
    assert held_ms.max() <= 60.0 + 2.0 + late_allowed, (held_ms.max(), machine)
    assert 45.0 < np.median(ms) < 55.0
    assert held_ms.std() > 2.0  # the jitter is real


def test_impairment_loss_duplicates_and_order(pair):
    a, b = pair
    inbox = Inbox()
    b.subscribe(keys.mocap_all("lab"), inbox,
                impairment=Impairment(delay_s=0.01, jitter_s=0.01, loss=0.3, duplicate=0.2, seed=5))
    time.sleep(0.3)
    for seq in range(300):
        a.publish(keys.mocap("lab", "cf1"), wire.Pose(body="cf1", t=time.time(), position=(0.0, 0.0, 0.0), seq=seq))
        time.sleep(0.001)
    time.sleep(0.5)
    seqs = [r.message.seq for r in inbox.items]
    assert seqs == sorted(seqs)  # delivered in time order
    unique = set(seqs)
    assert 150 < len(unique) < 260
    assert len(seqs) > len(unique)  # some duplicates


def test_liveliness_of_a_killed_process(spawn):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    events = []
    with Transport.open(PEER, listen=[endpoint]) as transport:
        transport.watch_liveliness(keys.alive_all("lab"), lambda key, up: events.append((keys.parse(key).name, up)))
        code = (
            "import time\n"
            "from scaffold_agents.runtime.config import Zenoh\n"
            "from scaffold_agents.runtime.transport import Transport\n"
            "from scaffold_agents.runtime import keys\n"
            f"t = Transport.open(Zenoh(mode='peer'), connect=['{endpoint}'])\n"
            "t.declare_token(keys.alive('lab', 'cf7'))\n"
            "print('ready', flush=True)\n"
            "time.sleep(60)\n"
        )
        child = spawn([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline().strip() == "ready"
        assert wait_for(lambda: ("cf7", True) in events)
        child.kill()
        assert wait_for(lambda: ("cf7", False) in events, timeout=5)
