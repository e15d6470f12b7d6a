"""FrameProcessor on the motioncapture package's own mock frames, with chosen arrival times."""

import math
from types import SimpleNamespace

import motioncapture
import pytest

from scaffold_agents.mocap.geometry import FrameTransform
from scaffold_agents.mocap.naming import BodyMap, parse_map
from scaffold_agents.mocap.systems import mock_rigid_bodies
from scaffold_agents.mocap.tracker import FrameProcessor, TrackerSettings
from scaffold_agents.runtime.config import parse_fleet
from tests.mocap.fleets import fleet_text

FLEET = parse_fleet(fleet_text())
T0 = 1.7e9
PERIOD = 0.01


def mock_frame(extra: str = "") -> dict:
    """One frame of the real mock backend: every fleet body at its start (plus ``extra`` bodies)."""
    spec = mock_rigid_bodies(FLEET) + (";" + extra if extra else "")
    return dict(motioncapture.connect("mock", {"rigid_bodies": spec}).rigidBodies)


def processor(**overrides) -> FrameProcessor:
    body_map = BodyMap.from_fleet(FLEET, overrides.pop("mapping", None))
    transform = overrides.pop("transform", None)
    return FrameProcessor(body_map, TrackerSettings(source="mock", **overrides), transform, FLEET.arena)


def play(proc, frames, start=0):
    """Feed frames at a steady 100 Hz; return the Poses per frame."""
    out = []
    for i, frame in enumerate(frames, start):
        out.append(proc.process(T0 + i * PERIOD, i * PERIOD, frame))
    return out


def test_steady_frames_become_poses_with_capture_times_and_sequence_numbers():
    proc = processor(latency_s=0.004)
    results = play(proc, [mock_frame()] * 30)
    first = next(i for i, poses in enumerate(results) if poses)
    assert first == 11  # the rhythm is learned before anything is published
    for i, poses in enumerate(results[first:], first):
        assert sorted(p.body for p in poses) == ["cf1", "cf2", "h1"]
        for pose in poses:
            assert pose.t == pytest.approx(T0 + i * PERIOD - 0.004, abs=1e-6)
            assert pose.seq == i - first
            assert pose.source == "mock"
            assert pose.velocity == (0.0, 0.0, 0.0)
            assert pose.orientation == (0.0, 0.0, 0.0, 1.0)
    by_id = {p.body: p for p in results[-1]}
    assert by_id["cf2"].position == pytest.approx((1.0, 5.0, 0.25), abs=1e-6)
    assert by_id["h1"].position == pytest.approx((4.0, 0.4, 0.0), abs=1e-6)


def test_unknown_bodies_are_counted_and_ignored():
    proc = processor()
    results = play(proc, [mock_frame("wand(0,0,0,1,0,0,0);Drone 7(1,1,1,1,0,0,0)")] * 20)
    assert all({p.body for p in poses} <= {"cf1", "cf2", "h1"} for poses in results)
    assert proc.snapshot()["unknown"] == {"wand": 20, "Drone 7": 20}
    unknown_events = [e for e in proc.drain_events() if e.kind == "unknown"]
    assert sorted(e.body for e in unknown_events) == ["Drone 7", "wand"]  # reported once each


def test_mapped_name_feeds_its_id():
    proc = processor(mapping=parse_map(["Drone01=cf1"]))
    frame = mock_frame("Drone01(2,2,1,1,0,0,0)")
    poses = play(proc, [frame] * 20)[-1]
    by_id = {p.body: p for p in poses}
    assert by_id["cf1"].position == pytest.approx((2.0, 2.0, 1.0))  # from Drone01, not from the body named cf1
    assert proc.snapshot()["unknown"] == {"cf1": 20}


def test_vanished_body_is_reported_lost_and_never_republished():
    proc = processor(lost_after_s=0.05)
    full = mock_frame()
    without_cf2 = {k: v for k, v in full.items() if k != "cf2"}
    results = play(proc, [full] * 20 + [without_cf2] * 20 + [full] * 10)
    assert all("cf2" not in {p.body for p in poses} for poses in results[20:40])
    assert all("cf1" in {p.body for p in poses} for poses in results[20:40])
    events = [(e.kind, e.body) for e in proc.drain_events()]
    assert ("lost", "cf2") in events and ("back", "cf2") in events
    assert events.index(("lost", "cf2")) < events.index(("back", "cf2"))
    seqs = [p.seq for poses in results for p in poses if p.body == "cf2"]
    assert seqs == list(range(len(seqs)))  # numbering continues where it stopped
    assert "cf2" in {p.body for p in results[-1]}


def test_stalled_stream_loses_every_body():
    proc = processor(lost_after_s=0.1)
    play(proc, [mock_frame()] * 20)
    proc.expire(19 * PERIOD + 0.05)
    assert proc.snapshot()["lost"] == []
    proc.expire(19 * PERIOD + 0.2)
    assert proc.snapshot()["lost"] == ["cf1", "cf2", "h1"]


def test_frozen_pose_is_treated_as_not_seen():
    proc = processor(frozen_after_s=0.2, lost_after_s=0.05)
    results = play(proc, [mock_frame()] * 40)  # the mock never moves: bit-identical poses
    published = [len(poses) for poses in results]
    assert sum(published) > 0
    assert published[-1] == 0  # 0.4 s of identical bits: not a live measurement
    kinds = {e.kind for e in proc.drain_events()}
    assert {"frozen", "lost"} <= kinds


def test_invalid_samples_are_skipped():
    proc = processor()
    frame = mock_frame()
    frame["cf1"] = SimpleNamespace(position=[math.nan, 0.0, 0.0], rotation=frame["cf1"].rotation)
    frame["h1"] = SimpleNamespace(position=frame["h1"].position, rotation=SimpleNamespace(w=0, x=0, y=0, z=0))
    results = play(proc, [frame] * 20)
    assert {p.body for p in results[-1]} == {"cf2"}
    assert proc.snapshot()["invalid"] == 40


def test_frames_after_a_gap_are_held_and_velocity_restarts():
    proc = processor()
    frames = [mock_frame()] * 20
    play(proc, frames)
    # 200 ms of silence, then a burst of 5 frames within a millisecond: the library's backlog.
    burst = [proc.process(T0 + 0.39 + k * 1e-4, 0.39 + k * 1e-4, frames[0]) for k in range(5)]
    assert burst == [[]] * 5
    resumed = play(proc, frames[:5], start=40)
    assert [len(p) for p in resumed] == [0, 0, 3, 3, 3]


def test_transform_and_outside_arena_warning():
    proc = processor(transform=FrameTransform((100.0, 0.0, 0.0)))
    poses = play(proc, [mock_frame()] * 20)[-1]
    assert {p.body: p.position[0] for p in poses}["cf1"] == pytest.approx(101.0)
    outside = [e for e in proc.drain_events() if e.kind == "outside"]
    assert sorted(e.body for e in outside) == ["cf1", "cf2", "h1"]
    assert "--origin" in outside[0].detail


def moving_frame(t: float) -> dict:
    """cf1 flying at 0.5 m/s along x, as a real system reports it (float32 numbers, noise-free here)."""
    import numpy as np

    rotation = SimpleNamespace(w=1.0, x=0.0, y=0.0, z=0.0)
    return {"cf1": SimpleNamespace(position=np.array([1.0 + 0.5 * t, 1.0, 1.0], dtype=np.float32), rotation=rotation)}


def test_repeated_frames_of_a_polled_backend_are_skipped():
    # qualisys asks QTM for the current frame: polled faster than the cameras, frames repeat.
    proc = processor(drop_repeated_frames=True)
    published = []
    for k in range(60):  # camera frames at 100 Hz, each delivered three times 1 ms apart
        frame = moving_frame(k * PERIOD)
        for copy in range(3):
            arrival = k * PERIOD + copy * 0.001
            published += proc.process(T0 + arrival, arrival, frame)
    assert proc.snapshot()["repeated"] == 60 * 2
    assert len(published) == 60 - 11
    assert [p.t for p in published] == pytest.approx([T0 + k * PERIOD for k in range(11, 60)])
    assert all(p.velocity[0] == pytest.approx(0.5, rel=1e-3) for p in published[3:])

