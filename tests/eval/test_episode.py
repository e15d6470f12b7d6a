"""The fast-time harness: seeded episodes reproduce to the bit; the node really flies through it."""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.eval.episode import EpisodeOptions, run_episode
from scaffold_agents.eval.runner import aggregate, job, run_many
from scaffold_agents.eval.scenario import episode, random_walkers
from scaffold_agents.runtime.config import parse_fleet
from tests.fleets import ROOT


def _pair():
    return parse_fleet((ROOT / "deploy" / "pair.toml").read_text())


@pytest.mark.slow
def test_same_seed_same_flight_other_seed_other_flight():
    fleet = _pair()
    options = EpisodeOptions(compute=0.005, max_time_s=3.5, keep_series=True, delay_s=0.05, jitter_s=0.02)
    a = run_episode(episode(fleet, 11, humans="file").fleet, 11, options)
    b = run_episode(episode(fleet, 11, humans="file").fleet, 11, options)
    c = run_episode(episode(fleet, 12, humans="file").fleet, 12, options)
    assert np.array_equal(a.truth.positions, b.truth.positions)
    assert not np.array_equal(a.truth.positions, c.truth.positions)
    # 3.5 s in: both robots are climbing off their pads on their own plans.
    assert (a.truth.positions[-1, :2, 2] > 0.2).all()
    assert all(a.metrics["per_robot"][r]["plans"] >= 30 for r in ("cf1", "cf2"))  # 10 Hz for 3.5 s
    assert a.outcome == "timeout" and a.metrics["collisions"]["robot_robot"] == 0


def test_walkers_cross_between_doors_on_different_walls():
    fleet = parse_fleet((ROOT / "deploy" / "eval_swap.toml").read_text())
    doors = {tuple(g) for g in fleet.candidate_goals()}
    walkers = random_walkers(fleet, 5)
    assert len(walkers) == len(fleet.humans)
    for h in walkers:
        assert tuple(h.start) in doors and {tuple(g) for g in h.goals} <= doors
        assert h.goals[0] != h.start and h.after_last_goal == "stop"
    assert [h.goals for h in random_walkers(fleet, 5)] == [h.goals for h in walkers]
    assert [h.goals for h in random_walkers(fleet, 6)] != [h.goals for h in walkers]


@pytest.mark.process
def test_parallel_runner_and_table_rows():
    fleet = _pair()
    options = EpisodeOptions(compute=0.005, max_time_s=1.0)
    rows = run_many([job(fleet, s, options, humans="file", tag="t") for s in (1, 2)], workers=2)
    assert [r["seed"] for r in rows] == [1, 2]
    table = aggregate(rows)
    assert table["episodes"] == 2 and table["timeouts"] == 2 and table["collision_free_pct"] == 100.0
