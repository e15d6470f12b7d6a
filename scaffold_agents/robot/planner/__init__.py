"""The planning block: time-varying search with TEB tubes, human risk, STP and age-aware inflation.

Pure library: arrays and frozen dataclasses in, arrays and dataclasses out; no
clock reads, no I/O. Start with :class:`TrajectoryPlanner` and
:class:`PlanRequest`; the safety argument is docs/safety.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from scaffold_agents.robot.planner.problem import (
    PeerPlan,
    Plan,
    PlannerConfig,
    PlanRequest,
    PlanResult,
    PlanStats,
    RiskFn,
)
from scaffold_agents.robot.planner.trajectory import Trajectory

if TYPE_CHECKING:
    from scaffold_agents.robot.planner.checker import Violation, check_plan
    from scaffold_agents.robot.planner.planner import TrajectoryPlanner, warm_up

__all__ = [
    "PeerPlan",
    "Plan",
    "PlannerConfig",
    "PlanRequest",
    "PlanResult",
    "PlanStats",
    "RiskFn",
    "Trajectory",
    "TrajectoryPlanner",
    "Violation",
    "check_plan",
    "warm_up",
]

_LAZY = {
    "TrajectoryPlanner": "scaffold_agents.robot.planner.planner",
    "warm_up": "scaffold_agents.robot.planner.planner",
    "check_plan": "scaffold_agents.robot.planner.checker",
    "Violation": "scaffold_agents.robot.planner.checker",
}


def __getattr__(name: str) -> Any:
    # the numba kernels load on first use, so the dataclasses stay cheap to import
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(name)
