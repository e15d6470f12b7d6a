"""A person who stands on a robot's pad for good: the robot lands next to it instead of hovering until the timeout.

Through the fast-time harness (the robot's own node, planner and predictor, the
lab's physics, crowd and mocap), so the whole chain is exercised: the pad is
judged blocked from the prediction, the keeper waits the fleet's bound, the
planner lands on a free spot within the landing radius, the mission lands.
"""

from __future__ import annotations

import numpy as np
import pytest

from scaffold_agents.eval.episode import EpisodeOptions, run_episode
from scaffold_agents.runtime.config import Fleet, load_fleet
from tests.fleets import ROOT


def _fleet(stuck_wait_after_s: float = 6.0, timeout_s: float = 60.0) -> Fleet:
    data = load_fleet(ROOT / "deploy" / "pair.toml").model_dump()
    data["robots"] = data["robots"][:1]  # cf1: (1, 1) -> (7, 5)
    data["humans"] = [{"id": "h1", "start": (7.0, 5.0), "goals": [(7.0, 5.0)], "speed_mps": 1.0}]
    data["planner"].update(pad_blocked_land_after_s=4.0, stuck_wait_after_s=stuck_wait_after_s, landing_radius_m=1.5)
    data["timing"]["mission_timeout_s"] = timeout_s
    return Fleet.model_validate(data)


@pytest.mark.slow
@pytest.mark.parametrize("stuck_wait_after_s, timeout_s", [(6.0, 60.0), (60.0, 40.0)],
                         ids=["stuck_first", "still_gaining_ground"])
def test_a_robot_whose_pad_a_person_stands_on_lands_near_it_and_keeps_clear_of_them(stuck_wait_after_s, timeout_s):
    # still_gaining_ground: the bound on the blocked pad alone decides; the robot is never
    # "stuck" before the timeout, so waiting for that as well would end in it.
    fleet = _fleet(stuck_wait_after_s, timeout_s)
    result = run_episode(fleet, 3, EpisodeOptions(compute=0.005, keep_series=True))
    truth = result.truth
    robot, human = truth.ids.index("cf1"), truth.ids.index("h1")
    final = truth.positions[-1, robot]
    goal = np.asarray(fleet.robots[0].goal)
    assert result.outcome == "completed", "the robot must end its mission, not hover until the timeout"
    assert result.collision_free
    assert final[2] < 0.05 and not truth.motors_on[-1, robot]
    off_pad = float(np.hypot(*(final[:2] - goal[:2])))
    assert fleet.planner.goal_tolerance_m < off_pad <= fleet.planner.landing_radius_m + 0.1
    gap = np.linalg.norm(truth.positions[:, robot, :2] - truth.positions[:, human, :2], axis=1)
    assert np.nanmin(gap) > truth.radii[robot] + truth.radii[human]
