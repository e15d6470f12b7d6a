"""The Foxglove scene the recorder writes, the console's replay of a log and the report's replay.gif, on a
synthetic run whose every position is known (tests/record/scenario.py)."""

from __future__ import annotations

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from PIL import Image

from scaffold_agents.console.replay import FRAME_PERIOD_S, ReplaySource
from scaffold_agents.errors import UserError
from scaffold_agents.record.foxglove_log import SceneLog
from scaffold_agents.record.mcap_log import LOG_NAME, LogWriter, read_log, topics_in
from scaffold_agents.record.replay_animation import REPLAY_NAME, replay_animation
from scaffold_agents.record.run_data import decode_record, load_run
from scaffold_agents.runtime.config import load_fleet
from tests.record.scenario import T0, Flight, Scenario, Walk

WALK = Walk("h1", (5, 7.5), (5, 6.5))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("scene")
    Scenario(flights=[Flight("cf1", (1, 2, 0), (9, 2, 0))], walks=[WALK], duration_s=8.0,
             obstacles=[{"name": "box", "min": (4, 0.2, 0), "max": (6, 1.0, 3)}]).write(run_dir)
    return run_dir


@pytest.fixture(scope="module")
def scene_log(run_dir, tmp_path_factory):
    """The run's log written again as the recorder writes it: every message, and the scene beside them."""
    out = tmp_path_factory.mktemp("recorded") / LOG_NAME
    fleet = load_fleet(run_dir / "fleet.toml")
    with LogWriter(out) as writer:
        scene = SceneLog(fleet, writer)
        for record in read_log(run_dir / LOG_NAME):
            message = decode_record(record)
            if message is not None:
                writer.write_message(record.topic, message, record.log_time)
                scene.add(message, record.log_time)
    (out.parent / "fleet.toml").write_bytes((run_dir / "fleet.toml").read_bytes())
    return out, scene.scenes_written


def _decoded(path, topic):
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(topics=[topic]):
            files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            pool = descriptor_pool.DescriptorPool()
            for file in files.file:
                pool.Add(file)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            yield message.log_time * 1e-9, cls.FromString(message.data)


def test_the_recorded_scene_is_foxglove_s_and_puts_people_where_they_were(scene_log):
    path, written = scene_log
    assert written == pytest.approx(8.0 / 0.1, abs=2)
    assert topics_in(path)["/scene"] == "foxglove.SceneUpdate"
    assert topics_in(path)["/tf"] == "foxglove.FrameTransforms"
    errors = []
    for t, scene in _decoded(path, "/scene"):
        entities = {e.id: e for e in scene.entities}
        assert {"arena", "obstacle/box", "robot/cf1"} <= set(entities)
        if "human/h1" in entities:
            body = entities["human/h1"].cylinders[0].pose.position
            truth = WALK.position(np.array([t - T0]))[0]
            errors.append(np.hypot(body.x - truth[0], body.y - truth[1]))
    # A pose is at most one 50 Hz period (and the 4 ms it took to arrive) older than the scene drawn after it.
    assert errors and max(errors) <= WALK.speed * 0.025
    assert len(list(_decoded(path, "/planner"))) >= 1  # the plan state's first outcome, logged once


def test_the_report_reads_past_the_scene(scene_log):
    path, _ = scene_log
    run = load_run(path.parent)
    assert run.unreadable == 0
    assert len(run.plans["cf1"]) == 8


def test_the_replay_has_a_frame_every_tenth_of_a_second_and_scrubs(run_dir):
    replay = ReplaySource(run_dir)
    # h1 walks its metre in the first second, then stands: a frame during the walk is checked too.
    h1_early = replay.view(T0 + 0.55)["humans"][0]["position"]
    assert np.linalg.norm(np.subtract(h1_early[:2], WALK.position(np.array([0.55]))[0][:2])) <= \
        WALK.speed * (FRAME_PERIOD_S + 0.025)
    assert len(replay.frames) == pytest.approx(8.0 / FRAME_PERIOD_S, abs=2)
    arena = replay.arena()
    assert arena["live"] is False and arena["end"] - arena["start"] == pytest.approx(8.0, abs=0.2)
    t = T0 + 4.15  # the plan made at 4.0 s arrived 2 ms later: in force in the next frame
    h1 = replay.view(t)["humans"][0]
    assert h1["id"] == "h1"
    # The frame at or before t: at most one frame period, plus a pose's period, behind.
    assert np.linalg.norm(np.subtract(h1["position"][:2], WALK.position(np.array([4.15]))[0][:2])) <= \
        WALK.speed * (FRAME_PERIOD_S + 0.025)
    assert replay.view(T0 - 100) == replay.frames[0] and replay.view(T0 + 100) == replay.frames[-1]
    cf1 = replay.view(t)["robots"][0]
    assert cf1["plan_seq"] == 4 and len(cf1["committed"]) >= 2


def test_a_folder_without_a_log_is_refused(tmp_path):
    with pytest.raises(UserError, match="no log.mcap"):
        ReplaySource(tmp_path)


def test_replay_gif_is_an_animation_of_the_run(run_dir):
    ok, note = replay_animation(run_dir / REPLAY_NAME, load_run(run_dir))
    assert ok and not note
    with Image.open(run_dir / REPLAY_NAME) as gif:
        assert gif.format == "GIF" and gif.n_frames == pytest.approx(8.0 / 0.25, abs=2)
