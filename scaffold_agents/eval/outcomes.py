"""What became of each robot, from ground truth: stuck time, landing near the goal, why a timeout.

Definitions (docs/metrics.md, "Scenes: stuck, landed near the goal, timeout causes"):

- **stuck**: an airborne robot is stuck from the last time it got ``progress_m``
  closer to its goal (horizontally) than its best so far, until it next does;
  within its arrival radius (the report's: goal tolerance plus the horizontal
  TEB of its last plan) it is never stuck, and a stretch ends when it lands.
  ``stuck_s`` of a robot is its longest stretch; of an episode, the longest of
  its robots.
- **home**: at its goal at the end (reached it and, at the last sample, within its arrival
  radius, on the floor for a pad), or landed near it;
- **landed near its goal**: the report's ``per_robot.*.landed_near_goal``
  (took off, and at the end on the floor with its motors off beside its goal:
  outside its arrival radius, within ``planner.landing_radius_m`` plus that radius).
- **timeout causes**: for every robot neither at its goal nor landed near it when
  the episode timed out, the first rule of :func:`classify_timeout` that holds
  over the episode's last ``window_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scaffold_agents.record.report import goal_on_floor

CAUSES = ("pad_blocked_by_person", "way_blocked_by_person", "boxed_in_by_peers", "planner_failure", "still_on_its_way",
          "other")


@dataclass(frozen=True)
class OutcomeRules:
    progress_m: float = 0.5  # closer than the best so far by this much: progress
    window_s: float = 5.0  # the "last seconds" a timeout cause is judged on
    pad_person_m: float = 1.0  # a person this close to the pad blocks it
    pad_share: float = 0.8  # ... at this share of the window's samples
    pad_approach_m: float = 2.5  # and the robot is this close to its pad (it is trying to land)
    way_person_m: float = 1.5  # a person this close to the robot is in its way
    way_lane_m: float = 1.0  # ... or this close to its straight line to the goal
    way_ahead_m: float = 4.0  # ... and no farther ahead than this
    peer_m: float = 1.0  # a peer this close to the robot or its pad boxes it in
    share: float = 0.5  # a condition "holds over the window" at this share of samples (or cycles)


def stuck_stretches(t: np.ndarray, distance: np.ndarray, airborne: np.ndarray, arrive_m: float,
                    progress_m: float = 0.5) -> tuple[float, float | None]:
    """(longest stuck stretch in s, start of the stretch still open at the last sample or None)."""
    longest, since, anchor = 0.0, None, np.inf
    for k in range(t.size):
        if not airborne[k] or not np.isfinite(distance[k]):
            since, anchor = None, np.inf  # on the floor (or unseen): no stretch
            continue
        if since is None or distance[k] <= anchor - progress_m or distance[k] <= arrive_m:
            since, anchor = float(t[k]), float(distance[k])
        longest = max(longest, float(t[k]) - since)
    return longest, since


def _share(mask: np.ndarray) -> float:
    return float(np.mean(mask)) if mask.size else 0.0


def _near_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray, lane_m: float, ahead_m: float) -> np.ndarray:
    """(T, H) True where a person is within ``lane_m`` of segment a->b and ``ahead_m`` of a (a, b: (T, 2))."""
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=-1), 1e-9)[:, None]
    rel = points - a[:, None, :]
    s = np.clip(np.sum(rel * ab[:, None, :], axis=-1) / length2, 0.0, 1.0)
    closest = a[:, None, :] + s[..., None] * ab[:, None, :]
    with np.errstate(invalid="ignore"):
        return (np.linalg.norm(points - closest, axis=-1) <= lane_m) & (np.linalg.norm(rel, axis=-1) <= ahead_m)


def classify_timeout(t: np.ndarray, robot_xy: np.ndarray, goal_xy: np.ndarray, no_progress: bool,
                     humans_xy: np.ndarray, peers_xy: np.ndarray, planner: list[tuple[float, str, str]],
                     rules: OutcomeRules = OutcomeRules()) -> str:
    """Why a robot was not home at the timeout, judged on the samples ``t`` of the last window.

    ``robot_xy`` (T, 2), ``humans_xy`` (T, H, 2), ``peers_xy`` (T, P, 2) (NaN: unseen);
    ``planner``: the robot's planning cycles in the window as (t, status, reason). In order:
    a person near its pad while it is near it (``pad_blocked_by_person``); no progress with a
    person near it or on its way (``way_blocked_by_person``); no progress with a peer near it
    or its pad, or most cycles failing or yielding because of peers (``boxed_in_by_peers``);
    most cycles failing (``planner_failure``); progress in the window (``still_on_its_way``: it
    was on its way when the timeout came); else ``other``.
    """
    goal = np.asarray(goal_xy, dtype=float)[:2]
    with np.errstate(invalid="ignore"):
        to_pad = np.linalg.norm(humans_xy - goal, axis=-1) if humans_xy.size else np.zeros((t.size, 0))
        robot_to_goal = np.linalg.norm(robot_xy - goal, axis=-1)
        if _share(np.any(to_pad <= rules.pad_person_m, axis=1)) >= rules.pad_share \
                and _share(robot_to_goal <= rules.pad_approach_m) >= rules.pad_share:
            return "pad_blocked_by_person"
        failed = [reason for _, status, reason in planner if status == "failed"]
        peer_cycles = [r for _, status, r in planner if ("peer" in r and status == "failed") or r.startswith("yield")]
        if no_progress and humans_xy.size:
            near = np.linalg.norm(humans_xy - robot_xy[:, None, :], axis=-1) <= rules.way_person_m
            lane = _near_segment(humans_xy, robot_xy, np.broadcast_to(goal, robot_xy.shape), rules.way_lane_m,
                                 rules.way_ahead_m)
            if _share(np.any(near | lane, axis=1)) >= rules.share:
                return "way_blocked_by_person"
        if no_progress:
            peers_near = np.zeros(t.size, dtype=bool)
            if peers_xy.size:
                peers_near = np.any((np.linalg.norm(peers_xy - robot_xy[:, None, :], axis=-1) <= rules.peer_m)
                                    | (np.linalg.norm(peers_xy - goal, axis=-1) <= rules.peer_m), axis=1)
            if _share(peers_near) >= rules.share or (planner and len(peer_cycles) >= rules.share * len(planner)):
                return "boxed_in_by_peers"
    if planner and len(failed) >= rules.share * len(planner):
        return "planner_failure"
    # Still gaining ground at the end: the timeout came first (the mission needed longer).
    return "other" if no_progress else "still_on_its_way"


def ended_at_goal(score, r: int, arrived: bool, arrive_m: float) -> bool:
    """Robot ``r`` reached its goal and is there at the last truth sample: within its arrival
    radius (horizontally) and, for a goal on the floor, down there.

    Arrival alone (the report's ``at_goal``) is the first time the robot was within the radius,
    at any height for a pad: a robot that flew over its pad, or left it again, is not home.
    """
    if not arrived or score.t.size == 0:
        return False
    last = score.robot_pos[-1, r]
    goal = np.asarray(score.run.fleet.robots[r].goal, dtype=float)
    if not np.isfinite(last).all() or float(np.hypot(*(last[:2] - goal[:2]))) > arrive_m:
        return False
    return not bool(score.airborne[-1, r]) if goal_on_floor(score, r) else True


def episode_outcomes(run, score, metrics: dict, planner_log: dict[str, list[tuple[float, str, str]]],
                     outcome: str, rules: OutcomeRules = OutcomeRules()) -> dict:
    """Stuck time, landings near the goal, robots home and timeout causes of one scored run.

    ``run``: the :class:`~scaffold_agents.record.run_data.RunData`; ``score``: its
    ``RunScore``; ``metrics``: ``compute_metrics``' dict; ``planner_log``: per robot, every
    planning cycle that searched as (t, status, reason).
    """
    t = score.t
    stuck, landed_near, home, causes = {}, [], [], {}
    last = t >= (t[-1] - rules.window_s) if t.size else np.zeros(0, dtype=bool)
    for r, robot in enumerate(run.fleet.robots):
        xy, goal = score.robot_pos[:, r, :2], np.asarray(robot.goal[:2], dtype=float)
        distance = np.linalg.norm(xy - goal, axis=1)
        airborne = score.airborne[:, r]
        arrive = metrics["per_robot"][robot.id]["arrival_radius_m"]  # the report's
        longest, since = stuck_stretches(t, distance, airborne, arrive, rules.progress_m)
        stuck[robot.id] = round(longest, 2)
        if metrics["per_robot"][robot.id]["landed_near_goal"]:  # the report's rule (planner.landing_radius_m)
            landed_near.append(robot.id)
        if ended_at_goal(score, r, metrics["per_robot"][robot.id]["at_goal"], arrive) or robot.id in landed_near:
            home.append(robot.id)
        elif outcome == "timeout" and t.size:
            no_progress = (since is not None and since <= t[-1] - rules.window_s) or not airborne[last].any()
            peers = [p for p in range(len(run.fleet.robots)) if p != r]
            window_planner = [c for c in planner_log.get(robot.id, []) if c[0] >= t[-1] - rules.window_s]
            causes[robot.id] = classify_timeout(
                t[last], xy[last], goal, bool(no_progress), score.human_pos[last][..., :2],
                score.robot_pos[last][:, peers, :2], window_planner, rules)
    return {"stuck_s": max(stuck.values(), default=0.0), "stuck_s_by_robot": stuck,
            "robots_landed_near_goal": len(landed_near), "landed_near_goal": landed_near,
            "robots_home": len(home), "timeout_causes": causes}
