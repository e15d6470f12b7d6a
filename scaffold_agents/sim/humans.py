"""A crowd of simulated pedestrians: goal-seeking walkers pushed around by social forces.

Pure numpy (no clock, no network): time advances only through :meth:`Crowd.step`.

Each human walks a list of goals at its own speed. Routes go around static
obstacles: the walker heads for the first waypoint of its exact shortest path
(:class:`~scaffold_agents.human_pred.shortest_path.VisibilityGraph`, corners
offset by the body radius plus a margin), re-chosen every ``reroute_period_s``
from wherever it has been pushed to. On top of that, a social-force model
(Helbing and Molnar 1995) acts on the velocity, none of which the predictor
knows about:

    dv/dt = (v0 e - v) / tau                                  drive toward the waypoint
          + sum_j A_h exp((r_i + r_j - d_ij) / B_h) w(phi) n_ij  other humans (stronger ahead)
          + side * |that| * right(e)                           pass others on the right
          + sum_k A_r exp((r_i + r_k - d_ik) / B_r) n_ik        robots (positions given each step),
          + side * |that ahead| * right(e)                       also passed on the right
          + sum_o A_w exp((r_i - d_io) / B_w) n_io              obstacle boxes and arena walls
          + noise

Speed is capped at ``max_speed_factor * v0``. After the force step, bodies that
still overlap are separated and bodies that entered an obstacle or left the
arena are put back (a hard contact constraint, as real bodies cannot
interpenetrate); ``contacts_resolved`` counts how often that was needed.

After its last goal a human either stops there (and keeps holding that spot
when pushed) or starts over at its first goal ("loop").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

from scaffold_agents.human_pred.grid import Box2, boxes_array
from scaffold_agents.human_pred.shortest_path import GoalRoutes, VisibilityGraph

if TYPE_CHECKING:
    from scaffold_agents.runtime.config import Fleet


@dataclass(frozen=True)
class SimHuman:
    id: str
    start: tuple[float, float]
    goals: tuple[tuple[float, float], ...]
    speed_mps: float = 1.2
    radius_m: float = 0.25
    after_last_goal: str = "stop"  # or "loop"


@dataclass(frozen=True)
class SocialForceParams:
    relaxation_s: float = 0.5
    human_strength_mps2: float = 5.0
    human_range_m: float = 0.5
    # Weight of humans behind (phi = 180 deg) relative to those ahead.
    anisotropy: float = 0.35
    side_step: float = 0.6
    robot_strength_mps2: float = 5.0
    robot_range_m: float = 0.5
    robot_radius_m: float = 0.2
    wall_strength_mps2: float = 6.0
    wall_range_m: float = 0.15
    noise_mps2: float = 0.1
    max_speed_factor: float = 1.3
    goal_tolerance_m: float = 0.3
    route_margin_m: float = 0.15
    reroute_period_s: float = 0.1


def _as_human(h) -> SimHuman:
    if isinstance(h, SimHuman):
        return h
    hid, start, goals, speed, radius, after = h
    return SimHuman(str(hid), tuple(start), tuple(tuple(g) for g in goals), float(speed), float(radius), str(after))


class Crowd:
    """Simulated humans; ``positions`` and ``velocities`` are (H, 2) arrays, in the order of ``ids``."""

    def __init__(
        self,
        humans: Iterable[SimHuman | tuple],
        arena: tuple[tuple[float, float], tuple[float, float]],
        obstacles: Sequence[Box2] = (),
        seed: int | None = 0,
        params: SocialForceParams = SocialForceParams(),
    ) -> None:
        self.humans = [_as_human(h) for h in humans]
        self.params = params
        self.ids = [h.id for h in self.humans]
        (x0, y0), (x1, y1) = arena
        self.arena_min = np.array([x0, y0], dtype=float)
        self.arena_max = np.array([x1, y1], dtype=float)
        self.boxes = boxes_array(obstacles)
        n = len(self.humans)
        for h in self.humans:
            if not h.goals:
                raise ValueError(f"human {h.id!r} has no goals")
            if h.after_last_goal not in ("stop", "loop"):
                raise ValueError(f"human {h.id!r}: after_last_goal must be 'stop' or 'loop'")
            if not (h.speed_mps > 0 and h.radius_m > 0):
                raise ValueError(f"human {h.id!r}: speed and radius must be positive")
        self.radius = np.array([h.radius_m for h in self.humans], dtype=float)
        self.speed = np.array([h.speed_mps for h in self.humans], dtype=float)
        self.positions = np.array([h.start for h in self.humans], dtype=float).reshape(n, 2)
        self.velocities = np.zeros((n, 2))
        self.goal_index = np.zeros(n, dtype=int)
        self.goals_reached = np.zeros(n, dtype=int)
        self.at_goal = np.zeros(n, dtype=bool)
        self.time = 0.0
        self.contacts_resolved = 0
        self.rng = np.random.default_rng(seed)
        clearance = (float(self.radius.max()) if n else 0.0) + params.route_margin_m
        self.graph = VisibilityGraph(tuple(self.arena_min), tuple(self.arena_max), obstacles, clearance)
        self._routes: dict[tuple[float, float], GoalRoutes] = {}
        self._waypoints = self.positions.copy()
        self._next_reroute = 0.0

    @classmethod
    def from_fleet(cls, fleet: "Fleet", seed: int | None = None, params: SocialForceParams = SocialForceParams()) -> "Crowd":
        humans = [SimHuman(h.id, h.start, tuple(h.goals), h.speed_mps, h.radius_m, h.after_last_goal) for h in fleet.humans]
        arena = ((fleet.arena.min[0], fleet.arena.min[1]), (fleet.arena.max[0], fleet.arena.max[1]))
        obstacles = [((o.min[0], o.min[1]), (o.max[0], o.max[1])) for o in fleet.obstacles]
        return cls(humans, arena, obstacles, fleet.sim.seed if seed is None else seed, params)

    @property
    def current_goals(self) -> np.ndarray:
        """(H, 2) the goal each human is walking to (or holding, once stopped)."""
        return np.array([h.goals[i] for h, i in zip(self.humans, self.goal_index)], dtype=float).reshape(-1, 2)

    def _routes_to(self, goal: tuple[float, float]) -> GoalRoutes:
        routes = self._routes.get(goal)
        if routes is None:
            routes = self._routes[goal] = self.graph.routes_to(goal)
        return routes

    def _advance_goals(self) -> None:
        goals = self.current_goals
        close = np.linalg.norm(self.positions - goals, axis=1) < self.params.goal_tolerance_m
        for i in np.flatnonzero(close & ~self.at_goal):
            h = self.humans[i]
            self.goals_reached[i] += 1
            if self.goal_index[i] + 1 < len(h.goals):
                self.goal_index[i] += 1
            elif h.after_last_goal == "loop":
                self.goal_index[i] = 0
            else:
                self.at_goal[i] = True

    def _reroute(self) -> None:
        goals = self.current_goals
        for i in range(len(self.humans)):
            self._waypoints[i] = self.graph.next_waypoint(self.positions[i : i + 1], self._routes_to(tuple(goals[i])))[0]

    def _wall_forces(self) -> np.ndarray:
        p = self.params
        force = np.zeros_like(self.positions)
        for lo, hi in self.boxes:
            nearest = np.clip(self.positions, lo, hi)
            away = self.positions - nearest
            dist = np.linalg.norm(away, axis=1)
            inside = dist < 1e-9
            # From inside a box (only after a hard push), head for the nearest face.
            if inside.any():
                centre = (lo + hi) / 2
                away[inside] = self.positions[inside] - centre
                dist[inside] = 0.0
            unit = away / np.maximum(np.linalg.norm(away, axis=1), 1e-9)[:, None]
            force += (p.wall_strength_mps2 * np.exp((self.radius - dist) / p.wall_range_m))[:, None] * unit
        for axis in range(2):
            low = self.positions[:, axis] - self.arena_min[axis]
            high = self.arena_max[axis] - self.positions[:, axis]
            force[:, axis] += p.wall_strength_mps2 * np.exp((self.radius - low) / p.wall_range_m)
            force[:, axis] -= p.wall_strength_mps2 * np.exp((self.radius - high) / p.wall_range_m)
        return force

    def _resolve_contacts(self) -> None:
        """Hard constraints: no overlapping bodies, nobody inside an obstacle or outside the arena."""
        n = len(self.humans)
        for _ in range(3):
            moved = False
            for i in range(n):
                for j in range(i + 1, n):
                    d = self.positions[i] - self.positions[j]
                    dist = float(np.hypot(*d))
                    gap = self.radius[i] + self.radius[j] - dist
                    if gap > 0:
                        unit = d / dist if dist > 1e-9 else np.array([1.0, 0.0])
                        self.positions[i] += 0.5 * gap * unit
                        self.positions[j] -= 0.5 * gap * unit
                        moved = True
            for i in range(n):
                r = self.radius[i]
                for lo, hi in self.boxes:
                    nearest = np.clip(self.positions[i], lo, hi)
                    d = self.positions[i] - nearest
                    dist = float(np.hypot(*d))
                    if dist >= r:
                        continue
                    moved = True
                    if dist > 1e-9:
                        self.positions[i] = nearest + d / dist * r
                    else:
                        # Inside: leave through the nearest face.
                        to_faces = np.array([self.positions[i] - lo, hi - self.positions[i]])
                        side, axis = np.unravel_index(np.argmin(to_faces), to_faces.shape)
                        self.positions[i, axis] = lo[axis] - r if side == 0 else hi[axis] + r
                clamped = np.clip(self.positions[i], self.arena_min + r, self.arena_max - r)
                if not np.array_equal(clamped, self.positions[i]):
                    self.positions[i] = clamped
                    moved = True
            if not moved:
                return
            self.contacts_resolved += 1

    def step(self, dt: float, robot_positions: np.ndarray | None = None) -> None:
        """Advance the crowd by ``dt`` seconds; robots (M, 2 or 3) push humans away."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt}")
        n = len(self.humans)
        if n == 0:
            self.time += dt
            return
        p = self.params
        self._advance_goals()
        if self.time >= self._next_reroute:
            self._reroute()
            self._next_reroute = self.time + p.reroute_period_s
        goals = self.current_goals
        to_goal = goals - self.positions
        goal_dist = np.linalg.norm(to_goal, axis=1)
        heading = self._waypoints - self.positions
        heading_norm = np.linalg.norm(heading, axis=1)
        e = heading / np.maximum(heading_norm, 1e-9)[:, None]
        # Stopped humans hold their spot: slow down into it instead of circling.
        desired_speed = np.where(self.at_goal, np.minimum(self.speed, goal_dist / p.relaxation_s), self.speed)
        desired_speed = np.where(heading_norm < 1e-6, 0.0, desired_speed)
        accel = (desired_speed[:, None] * e - self.velocities) / p.relaxation_s

        # Other humans.
        diff = self.positions[:, None, :] - self.positions[None, :, :]  # i minus j
        dist = np.linalg.norm(diff, axis=2)
        np.fill_diagonal(dist, np.inf)
        unit = diff / np.maximum(dist, 1e-9)[:, :, None]
        reach = self.radius[:, None] + self.radius[None, :]
        magnitude = p.human_strength_mps2 * np.exp((reach - dist) / p.human_range_m)
        # phi: angle between i's heading and the direction to j.
        cos_phi = -np.einsum("ijk,ik->ij", unit, e)
        weight = p.anisotropy + (1 - p.anisotropy) * (1 + cos_phi) / 2
        push = (magnitude * weight)[:, :, None] * unit
        accel += push.sum(axis=1)
        right = np.column_stack([e[:, 1], -e[:, 0]])
        ahead = np.where(cos_phi > 0, magnitude * weight, 0.0).sum(axis=1)
        accel += p.side_step * ahead[:, None] * right

        # Robots (their altitude is ignored: a drone overhead is still avoided).
        if robot_positions is not None and len(robot_positions):
            robots = np.asarray(robot_positions, dtype=float).reshape(len(robot_positions), -1)[:, :2]
            rdiff = self.positions[:, None, :] - robots[None, :, :]
            rdist = np.linalg.norm(rdiff, axis=2)
            runit = rdiff / np.maximum(rdist, 1e-9)[:, :, None]
            rmag = p.robot_strength_mps2 * np.exp((self.radius[:, None] + p.robot_radius_m - rdist) / p.robot_range_m)
            accel += (rmag[:, :, None] * runit).sum(axis=1)
            rcos = -np.einsum("ijk,ik->ij", runit, e)
            accel += p.side_step * np.where(rcos > 0, rmag, 0.0).sum(axis=1)[:, None] * right

        accel += self._wall_forces()
        if p.noise_mps2 > 0:
            accel += self.rng.normal(0.0, p.noise_mps2, size=accel.shape)

        self.velocities = self.velocities + dt * accel
        speed = np.linalg.norm(self.velocities, axis=1)
        cap = p.max_speed_factor * self.speed
        too_fast = speed > cap
        self.velocities[too_fast] *= (cap[too_fast] / speed[too_fast])[:, None]
        before = self.positions.copy()
        self.positions = self.positions + dt * self.velocities
        self._resolve_contacts()
        # What the constraint took away is not velocity the body keeps.
        self.velocities = (self.positions - before) / dt
        self.time += dt
