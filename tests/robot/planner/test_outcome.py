"""The plan outcome's kind is an enum; the published reason text keeps its old shape."""

from __future__ import annotations

import numpy as np

from scaffold_agents.robot.planner.outcome import PlanOutcome, reason_text
from scaffold_agents.robot.planner.planner import TrajectoryPlanner
from tests.robot.planner import scenes as S


def test_reason_text_is_the_kind_then_the_detail():
    assert reason_text(PlanOutcome.REACHED_GOAL) == "reached goal"
    assert reason_text(PlanOutcome.BAD_PEER_PLAN, "nan in teb") == "bad_peer_plan: nan in teb"
    assert len({o.value for o in PlanOutcome}) == len(PlanOutcome)


def test_a_failed_result_carries_the_kind_and_the_detail_apart():
    cfg = S.config((8.0, 6.0, 3.0))
    result = TrajectoryPlanner(cfg).plan(S.request(S.T0, (1.0, 1.0, 1.0), (7.0, 5.0, 1.0), speed=0.0))
    assert result.outcome is PlanOutcome.BAD_REQUEST
    assert result.detail == "speed_mps must be positive"
    assert result.reason == "bad_request: speed_mps must be positive"
    ok = TrajectoryPlanner(cfg).plan(S.request(S.T0, (1.0, 1.0, 1.0), (7.0, 5.0, 1.0)))
    assert ok.outcome is PlanOutcome.REACHED_GOAL and ok.reason == "reached goal" and np.isfinite(ok.max_risk)
