"""The recorder over real zenoh sessions: a router, publishing clients, the recorder as library and as process."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.util import wait_for_line
import zenoh
from mcap.reader import make_reader

from scaffold_agents.record.mcap_log import LOG_NAME, LogContents, LogWriter, read_log
from scaffold_agents.record.recorder import Recorder
from scaffold_agents.record.report import write_report
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport, zenoh_config
from tests.record.jsonschema_check import errors
from tests.record.scenario import Flight, Scenario, Walk, fleet_toml
from tests.runtime.messages import examples

CLIENT = Zenoh(mode="client")


def key_for(message):
    return keys.key_for("lab", message)


@pytest.fixture
def router():
    port = free_port()
    session = zenoh.open(zenoh_config(Zenoh(mode="router"), listen=[f"tcp/127.0.0.1:{port}"]))
    yield f"tcp/127.0.0.1:{port}"
    session.close()


@pytest.fixture
def fleet(tmp_path, router):
    path = tmp_path / "fleet.src.toml"
    path.write_text(fleet_toml([{"id": "cf1", "start": (1, 1, 0), "goal": (5, 5, 0)}], [],
                               extra=f'[zenoh]\nmode = "client"\nconnect = ["{router}"]\n'))
    return path


def wait_until(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.02)
    return predicate()


@pytest.mark.process
def test_records_every_valid_message_liveliness_and_rejections(tmp_path, fleet, router):
    run_dir = tmp_path / "run"
    sent = examples()
    with Recorder(fleet, run_dir) as recorder:
        publisher = Transport.open(CLIENT, connect=[router])
        try:
            token = publisher.declare_token(keys.alive("lab", "cf1"))
            probe = wire.Pose(body="probe", t=time.time(), position=(0.0, 0.0, 0.0))
            assert wait_until(lambda: (publisher.publish(keys.mocap("lab", "probe"), probe)
                                       or recorder.messages_written > 0), timeout=10)
            before = time.time()
            for message in sent:
                publisher.publish(key_for(message), message)
            publisher.publish_raw(keys.mocap("lab", "cf1"), b"\x93not a payload")
            publisher.publish_raw(keys.plan("lab", "cf2"), wire.encode(sent[0]))  # a Pose on a plan key
            publisher.publish(keys.plan("lab", "cf1"), sent[1])  # key names cf1, the plan cf2
            publisher.publish(keys.mocap("other", "cf1"), sent[0])  # another fleet: not ours
            time.sleep(0.3)
            token.undeclare()
            time.sleep(0.3)
            after = time.time()
        finally:
            publisher.close()
        time.sleep(0.2)
    summary = recorder.stop()
    assert summary.rejected == {"msgpack": 1, "type": 1, "key_mismatch": 1}
    assert (run_dir / "fleet.toml").read_text() == fleet.read_text()

    contents = LogContents()
    records = list(read_log(run_dir / LOG_NAME, contents=contents))
    assert not contents.truncated and contents.attachments["fleet.toml"] == fleet.read_bytes()
    by_topic = {}
    for record in records:
        by_topic.setdefault(record.topic, []).append(record)
    for message in sent:
        logged = [r for r in by_topic[key_for(message)] if r.schema_name == f"scaffold.{type(message).__name__}"]
        assert any(type(message).model_validate(json.loads(r.data)) == message for r in logged)
        record = logged[-1]
        assert before <= record.log_time <= after
        own = message.made_at if isinstance(message, wire.Plan) else message.t
        assert record.publish_time == pytest.approx(own, abs=1e-6)
    assert not any(t.startswith("scaffold/other") for t in by_topic)
    alive = [json.loads(r.data)["alive"] for r in by_topic[keys.alive("lab", "cf1")]]
    assert alive == [True, False]
    stats = json.loads(by_topic["recorder/stats"][-1].data)
    assert stats["rejected"] == summary.rejected and stats["written"] == summary.written == len(sent) + len(
        by_topic[keys.mocap("lab", "probe")])

    # The official reader sees an indexed file: one json channel per key, each with its jsonschema.
    with open(run_dir / LOG_NAME, "rb") as stream:
        reader = make_reader(stream)
        summary_record = reader.get_summary()
        assert summary_record is not None and summary_record.statistics.message_count == len(records)
        topics = {c.topic: c for c in summary_record.channels.values()}
        assert set(topics) == set(by_topic)
        for channel in topics.values():
            assert channel.message_encoding == "json"
            schema = summary_record.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
        for schema_record, channel, message in reader.iter_messages():
            assert errors(json.loads(message.data), json.loads(schema_record.data)) == [], channel.topic


@pytest.mark.process
def test_a_killed_recorder_leaves_a_readable_log(tmp_path, fleet, router, spawn):
    run_dir = tmp_path / "run"
    proc = spawn([sys.executable, "-m", "scaffold_agents.cli", "record", "--fleet", str(fleet), "--out", str(run_dir)],
                 stderr=subprocess.PIPE, text=True)
    wait_for_line(proc.stderr, "recording")
    publisher = Transport.open(CLIENT, connect=[router])
    try:
        time.sleep(0.5)
        for seq in range(300):
            publisher.publish(keys.mocap("lab", "h1"), wire.Pose(body="h1", t=time.time(), position=(1.0, 1.0, 0.0),
                                                                  seq=seq))
            time.sleep(0.005)
        time.sleep(1.5)  # past one flush period
    finally:
        publisher.close()
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    contents = LogContents()
    seqs = [json.loads(r.data)["seq"] for r in read_log(run_dir / LOG_NAME, contents=contents)
            if r.topic == keys.mocap("lab", "h1")]
    assert contents.truncated  # no footer: it never finished
    assert len(seqs) >= 280 and seqs == sorted(seqs)
    metrics = write_report(run_dir, figures=False)  # the report copes with the cut file
    assert metrics["recorder"]["log_truncated"] and any("cut short" in n for n in metrics["notes"])


@pytest.mark.process
def test_sigterm_and_duration_finish_the_file(tmp_path, fleet, router, spawn):
    for how in ("sigterm", "duration"):
        run_dir = tmp_path / how
        args = [sys.executable, "-m", "scaffold_agents.cli", "record", "--fleet", str(fleet), "--out", str(run_dir),
                "--json"] + (["--duration", "1.5"] if how == "duration" else [])
        proc = spawn(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for_line(proc.stderr, "recording")
        if how == "sigterm":
            time.sleep(0.5)
            proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert json.loads(out.strip().splitlines()[-1])["messages"] == 0
        contents = LogContents()
        list(read_log(run_dir / LOG_NAME, contents=contents))
        assert not contents.truncated, contents.problem


def test_read_log_stops_cleanly_at_a_cut(tmp_path):
    path = tmp_path / LOG_NAME
    messages = [wire.Pose(body="h1", t=1e9 + i, position=(float(i), 0.0, 0.0), seq=i) for i in range(200)]
    writer = LogWriter(path, chunk_size=1 << 30)
    sizes = []
    for i, message in enumerate(messages):
        writer.write_message(keys.mocap("lab", "h1"), message, 1e9 + i + 0.01)
        if i % 50 == 49:
            writer.flush()
            sizes.append(path.stat().st_size)
    data = path.read_bytes()
    writer.close()
    for cut_after, size in enumerate(sizes):
        for extra in (0, 7, 100):  # exactly at a chunk boundary, inside the next record, inside the next chunk
            path.write_bytes(data[: size + extra] if size + extra <= len(data) else data)
            contents = LogContents()
            seqs = [json.loads(r.data)["seq"] for r in read_log(path, contents=contents)]
            assert seqs == list(range(50 * (cut_after + 1))) and contents.truncated


@pytest.mark.process
def test_end_to_end_recording_then_report(tmp_path, router):
    """A synthetic flight replayed over zenoh into the recorder, then scored: the log round-trips."""
    source = tmp_path / "source"
    scenario = Scenario(flights=[Flight("cf1", (1, 2, 0), (9, 2, 0))], walks=[Walk("h1", (5, 7.5), (5, 6.5))],
                        duration_s=14.0)
    scenario.write(source)
    fleet = source / "fleet.toml"
    fleet.write_text(fleet.read_text() + f'[zenoh]\nmode = "client"\nconnect = ["{router}"]\n')
    replay = [(r.topic, r.schema_name, r.data) for r in read_log(source / LOG_NAME) if r.topic.startswith("scaffold/")]
    run_dir = tmp_path / "run"
    with Recorder(fleet, run_dir) as recorder:
        publisher = Transport.open(CLIENT, connect=[router])
        try:
            probe = wire.Pose(body="probe", t=time.time(), position=(0.0, 0.0, 0.0))
            assert wait_until(lambda: (publisher.publish(keys.mocap("lab", "probe"), probe)
                                       or recorder.messages_written > 0), timeout=10)
            for i, (topic, _, data) in enumerate(replay):
                message = keys.parse(topic).message_type.model_validate(json.loads(data))
                publisher.publish(topic, message)
                if i % 200 == 0:
                    time.sleep(0.01)  # DROP congestion control: do not outrun the router
            assert wait_until(lambda: recorder.messages_written >= len(replay), timeout=20)
        finally:
            publisher.close()
    assert recorder.stop().written >= len(replay)
    original = write_report(source, figures=False)
    recorded = write_report(run_dir, figures=False)
    for name in ("robots_at_goal", "collisions", "min_sep_robot_human_m", "teb_violations", "mission_time_s",
                 "plan_ms_p99", "message_age_ms_p99"):
        assert recorded[name] == original[name], name
