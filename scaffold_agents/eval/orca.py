"""ORCA as the robots' planner: the reactive, decentralized baseline (``pyrvo``, RVO2's ORCA).

Each robot runs this in place of its planning cycle, once per planning
period, from the same inputs (its pose, its goal, the humans' mocap, the
peers' latest plans) and flies the answer with the same FaSTrack tracker:

1. Climb vertically from the pad to the flight height at the speed limit.
2. Cruise: one ORCA step (van den Berg et al., 2011) in the horizontal plane.
   The robot is an agent of radius body + TEB (the same margin our planner
   keeps) whose preferred velocity points at the goal at the speed limit
   (slowing to arrive in one period); the other robots are agents at their
   plans' reference position and velocity now, the humans agents at their
   latest mocap position extrapolated with their velocity (least squares
   over ``HUMAN_WINDOW_S``), the static boxes ORCA obstacles. The new
   velocity is held for ``HOLD_PERIODS`` planning periods, then a hover.
3. Over the goal: descend to the pad.

ORCA assumes every agent takes half of each avoidance (reciprocity); the
humans here do react to robots (social forces), but not the ORCA way. It has
no notion of delay, prediction or commitment: that is what it is compared for.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
import pyrvo

from scaffold_agents.robot.planner.problem import Plan
from scaffold_agents.robot.planner.trajectory import Trajectory
from scaffold_agents.robot.planning import PlanningInputs, PlanningOutputs
from scaffold_agents.runtime import wire
from scaffold_agents.runtime.config import Fleet

NEIGHBOUR_DIST_M = 5.0
MAX_NEIGHBOURS = 10
TIME_HORIZON_S = 2.0
TIME_HORIZON_OBSTACLES_S = 1.0
HOLD_PERIODS = 2
HUMAN_WINDOW_S = 0.5
ARRIVED_M = 0.02
LAYER_M = 0.5  # peers within this of our height are in our plane


class OrcaCycle:
    """One robot's ORCA planner, with the planning cycle's interface (``run``)."""

    def __init__(self, fleet: Fleet, robot_id: str, bound) -> None:
        robot = fleet.robot(robot_id)
        self.speed = fleet.robot_type(robot_id).planner_speed_mps
        self.body_radius = robot.body_radius_m
        self.height = fleet.planner.flight_height_m
        self.period = 1.0 / fleet.timing.planning_rate_hz
        self.commit_s = fleet.timing.commit_horizon_s
        self.bound = bound
        self.human_radius = max((h.radius_m for h in fleet.humans), default=0.25)
        self.obstacles = [[(o.min[0], o.min[1]), (o.max[0], o.min[1]), (o.max[0], o.max[1]), (o.min[0], o.max[1])]
                          for o in fleet.obstacles]
        self._tracks: dict[str, deque] = {}
        self._last: Plan | None = None
        self._descending = False

    # -- inputs -------------------------------------------------------------------------
    def _observe(self, observations: dict[str, list[tuple[float, float, float]]]) -> None:
        for human_id, samples in observations.items():
            track = self._tracks.setdefault(human_id, deque())
            track.extend(samples)
            while track and track[0][0] < track[-1][0] - HUMAN_WINDOW_S:
                track.popleft()

    def _humans(self, t_now: float) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for track in self._tracks.values():
            if not track:
                continue
            data = np.asarray(track)
            p = data[-1, 1:3]
            v = np.zeros(2)
            dt = data[:, 0] - data[:, 0].mean()
            if len(data) >= 2 and dt.max() - dt.min() > 0.05:
                v = (dt[:, None] * (data[:, 1:3] - data[:, 1:3].mean(axis=0))).sum(axis=0) / float((dt * dt).sum())
            out.append((p + v * min(1.0, max(0.0, t_now - data[-1, 0])), v))
        return out

    # -- the cycle ------------------------------------------------------------------------
    def run(self, inputs: PlanningInputs) -> PlanningOutputs:
        started = time.perf_counter()
        self._observe(inputs.observations)
        teb = wire.vector3(self.bound(inputs.pose_age_s, inputs.mode == "holding"))
        pose = inputs.pose
        if pose is None:
            return PlanningOutputs(None, "grounded", False, teb)
        t = inputs.t_now
        if inputs.mode in ("estopped", "failed", "holding") or not inputs.wants_flight:
            self._last = None
            self._descending = False
            state: wire.PlanState = ("estopped" if inputs.mode == "estopped"
                                     else "fallback" if inputs.mode == "holding" else "grounded")
            plan = Plan(Trajectory.hover(t, np.asarray(pose.position)), made_at=t, committed_until=t + self.commit_s)
            return PlanningOutputs(plan, state, False, teb)
        ref = self._last.trajectory.position_at(t) if self._last is not None else np.asarray(pose.position, float)
        goal = np.asarray(inputs.goal, dtype=float)
        v = self.speed
        to_goal = goal[:2] - ref[:2]
        if self._descending or np.abs(to_goal).max() <= ARRIVED_M:
            self._descending = True
            end = np.array([goal[0], goal[1], goal[2]])
            duration = max(abs(ref[2] - end[2]), float(np.abs(end[:2] - ref[:2]).max())) / v
            trajectory = Trajectory.from_waypoints([t, t + max(duration, 1e-3)], [ref, end])
        elif ref[2] < self.height - 1e-3:
            top = np.array([ref[0], ref[1], self.height])
            trajectory = Trajectory.from_waypoints([t, t + (self.height - ref[2]) / v], [ref, top])
        else:
            velocity = self._orca_velocity(ref, to_goal, teb, inputs, t)
            hold = HOLD_PERIODS * self.period
            step = velocity * hold
            distance = float(np.linalg.norm(to_goal))
            if float(np.linalg.norm(step)) > distance and distance > 0:
                step = to_goal  # arrive instead of overshooting
            end = np.array([ref[0] + step[0], ref[1] + step[1], self.height])
            start = np.array([ref[0], ref[1], self.height])
            if float(np.abs(step).max()) < 1e-6:
                trajectory = Trajectory.hover(t, start)
            else:
                duration = max(hold, float(np.abs(step).max()) / v)
                trajectory = Trajectory.from_waypoints([t, t + duration], [start, end])
        plan = Plan(trajectory, made_at=t, committed_until=t + self.period)
        self._last = plan
        return PlanningOutputs(plan, "nominal", True, teb, status="ok", reason="orca",
                               plan_ms=(time.perf_counter() - started) * 1e3)

    def _orca_velocity(self, ref: np.ndarray, to_goal: np.ndarray, teb, inputs: PlanningInputs,
                       t: float) -> np.ndarray:
        v = self.speed
        radius = self.body_radius + max(teb[0], teb[1])
        sim = pyrvo.RVOSimulator(self.period, NEIGHBOUR_DIST_M, MAX_NEIGHBOURS, TIME_HORIZON_S,
                                 TIME_HORIZON_OBSTACLES_S, radius, v)
        me = sim.add_agent((float(ref[0]), float(ref[1])))
        distance = float(np.linalg.norm(to_goal))
        preferred = to_goal / distance * min(v, distance / self.period) if distance > 1e-9 else np.zeros(2)
        sim.set_agent_pref_velocity(me, (float(preferred[0]), float(preferred[1])))
        for peer in inputs.peers:
            p = peer.trajectory.position_at(t)
            if abs(p[2] - ref[2]) > LAYER_M:
                continue
            w = peer.trajectory.velocity_at(t)
            peer_radius = peer.body_radius_m + float(max(peer.teb_m[0], peer.teb_m[1]))
            agent = sim.add_agent((float(p[0]), float(p[1])), NEIGHBOUR_DIST_M, MAX_NEIGHBOURS, TIME_HORIZON_S,
                                  TIME_HORIZON_OBSTACLES_S, peer_radius, max(v, peer.speed_mps),
                                  (float(w[0]), float(w[1])))
            sim.set_agent_pref_velocity(agent, (float(w[0]), float(w[1])))
        for p, w in self._humans(t):
            agent = sim.add_agent((float(p[0]), float(p[1])), NEIGHBOUR_DIST_M, MAX_NEIGHBOURS, TIME_HORIZON_S,
                                  TIME_HORIZON_OBSTACLES_S, self.human_radius, 2.5, (float(w[0]), float(w[1])))
            sim.set_agent_pref_velocity(agent, (float(w[0]), float(w[1])))
        for polygon in self.obstacles:
            sim.add_obstacle(polygon)
        if self.obstacles:
            sim.process_obstacles()
        sim.do_step()
        out = sim.get_agent_velocity(me)
        velocity = np.array([out.x, out.y], dtype=float)
        speed = float(np.linalg.norm(velocity))
        return velocity * (v / speed) if speed > v else velocity
