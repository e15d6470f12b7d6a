"""A :class:`~scaffold_agents.console.fleet_view.Snapshot` as the JSON the page draws from.

Plain lists and numbers only, rounded to the millimetre (the page draws at centimetres), so that
one frame of the pair fleet is a few kilobytes at the page's 10 Hz.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scaffold_agents.console.fleet_view import HumanView, RobotView, Snapshot
from scaffold_agents.runtime.config import Fleet


def _xyz(point: Any) -> list[float] | None:
    return None if point is None else [round(float(v), 3) for v in point]


def _points(points: np.ndarray, max_points: int = 60) -> list[list[float]]:
    if len(points) > max_points:  # keep the ends: a long plan thinned evenly for the map
        picks = np.unique(np.linspace(0, len(points) - 1, max_points).round().astype(int))
        points = points[picks]
    return np.round(points, 3).tolist()


def arena_json(fleet: Fleet) -> dict[str, Any]:
    """What does not change during a run: the arena, the obstacles, the bodies' names and sizes."""
    return {
        "fleet": fleet.name,
        "arena": {"min": list(fleet.arena.min), "max": list(fleet.arena.max)},
        "obstacles": [{"name": o.name, "min": list(o.min), "max": list(o.max)} for o in fleet.obstacles],
        "robots": [r.id for r in fleet.robots],
        "humans": [h.id for h in fleet.humans],
        "flight_height_m": fleet.planner.flight_height_m,
        "prediction_horizon_s": fleet.prediction.horizon_s,
    }


def _status_json(robot: RobotView) -> dict[str, Any]:
    status = robot.status
    if status is None:
        return {}
    return {
        "mode": str(status.mode.value), "battery_v": round(status.battery_v, 2),
        "link_quality": round(status.link_quality, 2), "replan_hz": round(status.replan_hz, 1),
        "plan_ms": round(status.plan_ms, 1), "plan_failures": status.plan_failures,
        "teb_violations": status.teb_violations, "goal_reached": status.goal_reached,
        "detail": status.detail, "status_t": status.t,
    }


def robot_json(robot: RobotView) -> dict[str, Any]:
    return {
        "id": robot.id, "position": _xyz(robot.position), "pose_t": robot.pose_t,
        "teb_m": _xyz(robot.teb_m), "committed": _points(robot.committed), "rest": _points(robot.rest),
        "plan_state": robot.plan_state, "plan_seq": robot.plan_seq,
        "plan_age_s": None if robot.plan_age_s is None else round(robot.plan_age_s, 3),
        "goal": _xyz(robot.goal), "alive": robot.alive, **_status_json(robot),
    }


def human_json(human: HumanView) -> dict[str, Any]:
    return {"id": human.id, "position": _xyz(human.position), "velocity": _xyz(human.velocity),
            "pose_t": human.pose_t, "reach_m": round(human.reach_m, 3),
            "beta": {rid: round(b, 3) for rid, b in human.beta.items()}}


def snapshot_json(snapshot: Snapshot) -> dict[str, Any]:
    return {"t": snapshot.t, "robots": [robot_json(r) for r in snapshot.robots],
            "humans": [human_json(h) for h in snapshot.humans]}
