"""Integration with the real human predictor: deploy/pair.toml flown kinematically.

Two robots whose straight paths cross, two humans walking through the
crossing, the real confidence-aware predictor observing them every cycle, the
real planner replanning every cycle from its previous plan against the other
robot's plan of the cycle before. Every plan is run through the dense-time
checker with the predictor's own risk function.
"""

from pathlib import Path

import numpy as np

from scaffold_agents.bench.planning import replay_mission
from scaffold_agents.runtime.config import load_fleet

ROOT = Path(__file__).resolve().parents[3]


def test_pair_mission_with_real_predictions():
    fleet = load_fleet(ROOT / "deploy" / "pair.toml")
    out = replay_mission(fleet, max_cycles=400, check_every=1, teb_m=np.array([0.24, 0.24, 0.22]))
    assert out["robots_at_goal"] == 2
    assert out["checker_violations"] == 0 and out["checked"] > 300
    assert out["statuses"].get("failed", 0) == 0 and out["success_rate"] == 1.0
    assert out["ok_rate"] >= 0.95
    assert out["min_sep_robot_robot_m"] > 0.0
    assert out["min_sep_robot_human_m"] > 0.0
