"""The paper's humans in the lab: they cross the plaza to their goals, around obstacles and each other.

Driven faster than real time through ``SimCore`` (the lab's own stepping:
humans at 50 Hz, pushed by the drones' true positions), then the same crowd
seen through the lab's mocap and truth on Zenoh.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from scaffold_agents.runtime.config import load_fleet, parse_fleet
from scaffold_agents.sim.core import SimCore
from scaffold_agents.sim.humans import SocialForceParams
from scaffold_agents.sim.lab import load_crowd
from tests.sim.conftest import udp_ports, wait_until

pytestmark = pytest.mark.timeout(90)

PAPER = Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"
CONTACT_TOLERANCE_M = 0.02


def _inside_box(points: np.ndarray, lo, hi, margin: np.ndarray) -> np.ndarray:
    """True where a disc (centre, radius ``margin``) overlaps the box's x-y footprint."""
    nearest = np.clip(points, np.asarray(lo)[:2], np.asarray(hi)[:2])
    return np.linalg.norm(points - nearest, axis=1) < margin


def test_paper_humans_reach_their_goals_without_walking_through_anything():
    fleet = load_fleet(PAPER)
    core = SimCore(fleet, 1000.0, crowd=load_crowd(fleet))
    radii = np.array([h.radius_m for h in fleet.humans])
    goals = np.array([h.goals[-1] for h in fleet.humans])
    starts = np.array([h.start for h in fleet.humans])
    assert core.human_ids == [h.id for h in fleet.humans]
    worst_overlap = 0.0
    crossed = np.zeros(len(radii), dtype=bool)
    t = core.t
    for _ in range(int(60.0 / 0.02)):
        t += 0.02
        core.advance(t)
        p = core.human_positions(core.t)[:, :2]
        for obstacle in fleet.obstacles:
            overlap = _inside_box(p, obstacle.min, obstacle.max, radii - CONTACT_TOLERANCE_M)
            assert not overlap.any(), f"{np.array(core.human_ids)[overlap]} inside {obstacle.name} at t={t - 1000:.2f}"
        d = np.linalg.norm(p[:, None] - p[None], axis=2) - (radii[:, None] + radii[None])
        np.fill_diagonal(d, np.inf)
        worst_overlap = max(worst_overlap, -d.min())
        assert np.all(p >= np.array(fleet.arena.min[:2]) - 1e-9) and np.all(p <= np.array(fleet.arena.max[:2]) + 1e-9)
        crossed |= np.linalg.norm(p - starts, axis=1) > 0.5 * np.linalg.norm(goals - starts, axis=1)
    assert worst_overlap < CONTACT_TOLERANCE_M, f"two humans overlapped by {worst_overlap:.3f} m"
    final = core.human_positions(core.t)[:, :2]
    distance = np.linalg.norm(final - goals, axis=1)
    assert crossed.all()
    # Every human at its goal. h6 and h9 share theirs: the one who comes second stops a body width
    # and a personal gap (the crowd's queue_gap_m) from the one standing there.
    shared = np.array([sum(g == h.goals[-1] for g in (o.goals[-1] for o in fleet.humans)) > 1 for h in fleet.humans])
    allowed = np.where(shared, 0.35 + 2 * radii + SocialForceParams().queue_gap_m, 0.35)
    assert np.all(distance < allowed), dict(zip(core.human_ids, distance.round(2)))
    speeds = np.linalg.norm(core.human_velocities()[:, :2], axis=1)
    # Arrived and stopped ("after_last_goal = stop"); the two sharing a goal may still jostle.
    assert np.median(speeds) < 0.1 and np.all(speeds < 0.6)


@pytest.mark.process
def test_humans_are_in_the_mocap_and_truth_streams(lab_factory):
    from scaffold_agents.runtime import keys, wire
    from scaffold_agents.runtime.config import Zenoh
    from scaffold_agents.runtime.net import free_port
    from scaffold_agents.runtime.transport import Transport
    from scaffold_agents.sim.sink import ZenohSink

    port = udp_ports(1)[0]
    fleet = parse_fleet(f"""
name = "crowd"
[arena]
min = [0.0, 0.0, 0.0]
max = [10.0, 6.0, 2.5]
[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:{port}"
start = [5.0, 1.0, 0.0]
goal = [5.0, 5.0, 0.0]
[[humans]]
id = "h1"
start = [0.5, 3.0]
goals = [[9.5, 3.0]]
speed_mps = 1.2
""")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sink = ZenohSink(Transport.open(Zenoh(mode="peer"), listen=[endpoint]), fleet)
    with Transport.open(Zenoh(mode="peer"), connect=[endpoint]) as observer:
        poses, truths = [], []
        observer.subscribe(keys.mocap(fleet.name, "h1"), lambda r: poses.append(r.message), expected=wire.Pose)
        observer.subscribe(keys.truth_all(fleet.name), lambda r: truths.append(r.message), expected=wire.Truth)
        lab_factory(fleet, sink=sink, crowd="fleet")
        assert wait_until(lambda: len(poses) > 150, 10.0)
        time.sleep(1.0)
    walked = [p for p in poses if p.t > poses[0].t + 0.5]
    speed = np.median([np.linalg.norm(p.velocity[:2]) for p in walked])
    assert speed == pytest.approx(1.2, rel=0.2)  # a walker, at its speed
    assert all(abs(p.position[2]) < 0.01 for p in walked)  # at floor height, plus mocap noise
    last = truths[-1]
    assert last.ids == ["cf1", "h1"] and last.kinds == ["robot", "human"]
    assert last.radii[1] == fleet.humans[0].radius_m
    assert last.positions[1, 0] > 1.0
