"""A crowd of simulated pedestrians: people who walk, stop, stand, run and walk in pairs.

Pure numpy (no clock, no network): time advances only through :meth:`Crowd.step`.
Compiled helpers: the navigation field (:mod:`scaffold_agents.sim.navfield`),
the social forces (:mod:`scaffold_agents.sim.social`) and the contact
constraint (:mod:`scaffold_agents.sim.contacts`).

The crowd shares none of the predictor's assumptions (and imports nothing
from ``human_pred``): people route on their own travel-time field, which keeps
them off walls and corners instead of along the exact shortest path, and a
social-force model (Helbing and Molnar 1995) acts on the velocity:

    dv/dt = (v_des - v) / tau                                 drive: route, pace, stopping, holding a spot
          + sum_j A_h exp((r_i + r_j - d_ij) / B_h) w(phi) n_ij  other humans (stronger ahead)
          + side * |that ahead| * right(e)                     pass others on the right
          + sum_k A_k exp((r_i + r_k - d_ik) / B_k) n_ik        drones: hovering ones from afar,
          + side * |that ahead| * right(e)                       parked ones like furniture
          + sum_o A_w exp((r_i - d_io) / B_w) n_io              obstacle boxes and arena walls
          + noise

v_des is the person's speed along -grad T of the field to the current goal,
braking comfortably (v <= sqrt(2 a d)) for a goal where they will stand. At
a goal with ``wait_s`` they stand that long, holding the spot (pushed aside,
they step back), then walk on; after the last goal they stand there for good
("stop") or start over ("loop"). A companion has no route of its own: it
takes its partner's route and pace and keeps a slot beside them (behind them
where there is no room beside, as in a doorway), and the pair push each
other only at contact range. A goal somebody stands at is taken: newcomers
stop beside them (and anyone held up near their goal stops where they are),
never in or at the mouth of a narrow passage (:mod:`scaffold_agents.sim.passages`),
where a queue would block it for good. Before a passage a flying drone is in,
people wait aside until it is through (for a while). People stalled head on with someone coming the other way (a doorway
counterflow) give way by a priority drawn from the seed.

Speed is capped at ``max_speed_factor * v0``. After the force step a hard
contact constraint separates overlapping bodies and puts back anyone inside
an obstacle, a parked drone (z below ``parked_below_m``) or outside the
arena; ``contacts_resolved`` counts the sweeps that had to move someone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

from scaffold_agents.sim.contacts import resolve_contacts
from scaffold_agents.sim.navfield import Box2, NavParams, boxes_array, room_grid
from scaffold_agents.sim.social import social_accel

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
    wait_s: tuple[float, ...] = ()  # seconds standing at each goal; empty: none
    companion: str | None = None  # walks beside this human (their route and pace)


@dataclass(frozen=True)
class SocialForceParams:
    relaxation_s: float = 0.5
    human_strength_mps2: float = 5.0
    human_range_m: float = 0.5
    # Weight of humans behind (phi = 180 deg) relative to those ahead.
    anisotropy: float = 0.35
    side_step: float = 0.6
    # Hovering drones: people give them a wide berth (about 1.2-1.5 m centre to centre head on).
    robot_strength_mps2: float = 8.0
    robot_range_m: float = 0.8
    robot_radius_m: float = 0.2
    # A drone lower than this above the floor stands on it: walked around like furniture, never onto.
    parked_below_m: float = 0.3
    parked_strength_mps2: float = 4.0
    parked_range_m: float = 0.3
    wall_strength_mps2: float = 6.0
    wall_range_m: float = 0.1
    # Pairs walk this far apart, centre to centre, and only push each other at contact range.
    companion_spacing_m: float = 0.7
    companion_range_m: float = 0.05
    companion_gain_per_s: float = 1.5
    noise_mps2: float = 0.1
    max_speed_factor: float = 1.3
    goal_tolerance_m: float = 0.3
    # A goal somebody stands at is taken: within this gap of them (body to body) a newcomer stops too.
    queue_gap_m: float = 0.6
    # Held up this near their goal (see stuck_fraction), people stop where they are.
    blocked_goal_m: float = 1.0
    # Deceleration people are comfortable with when they stop at a goal.
    stopping_decel_mps2: float = 0.5
    # Below this speed a person is standing: they keep the way they last faced.
    facing_speed_mps: float = 0.3
    contact_sweeps: int = 10
    # People meeting head on in a doorway can push against each other for ever (counterflows jam): when one
    # makes less route progress than this fraction of its pace (smoothed over progress_s) with
    # somebody coming the other way within yield_range_m, the one of lower priority (drawn from
    # the seed) backs off to its right for yield_s and lets the other through.
    stuck_fraction: float = 0.2
    progress_s: float = 1.0
    yield_range_m: float = 1.5
    yield_s: float = 2.5
    yield_speed_fraction: float = 0.6
    # Narrower than twice the berth people give a hovering drone, a way is a passage (sim.passages): a
    # person about to enter one (it is within passage_lookahead_m ahead) that a flying drone is in
    # (or within passage_drone_near_m of) waits beside its mouth, passage_aside_m clear of the strip
    # the passage sweeps along its way (sim.passages), until it is through, for at most
    # passage_patience_s; then they walk on, and wait for none as long.
    passage_width_m: float = 2.4
    passage_drone_near_m: float = 0.4
    passage_lookahead_m: float = 2.0
    passage_aside_m: float = 0.9
    passage_patience_s: float = 20.0
    # Somebody standing who has been kept further than spot_slack_m off their spot for spot_give_up_s
    # (by a drone hovering near it, or by others crowding round) stands where they are instead: people
    # do not push back to a spot for ever, and a crowd that did would never stand still. Stepping aside
    # for somebody passing takes a few seconds (then they go back).
    spot_slack_m: float = 0.3
    spot_give_up_s: float = 8.0
    nav: NavParams = NavParams()


def _as_human(h) -> SimHuman:
    if isinstance(h, SimHuman):
        return h
    hid, start, goals, speed, radius, after, *rest = h
    wait = tuple(float(w) for w in rest[0]) if rest and rest[0] else ()
    companion = str(rest[1]) if len(rest) > 1 and rest[1] is not None else None
    return SimHuman(str(hid), tuple(start), tuple(tuple(g) for g in goals), float(speed), float(radius),
                    str(after), wait, companion)


def _check(humans: Sequence[SimHuman]) -> None:
    ids = [h.id for h in humans]
    if len(set(ids)) != len(ids):
        raise ValueError("human ids must be unique")
    for h in humans:
        if h.companion is None and not h.goals:
            raise ValueError(f"human {h.id!r} has no goals")
        if h.companion is not None and h.companion not in ids:
            raise ValueError(f"human {h.id!r}: companion {h.companion!r} is not in the crowd")
        if h.after_last_goal not in ("stop", "loop"):
            raise ValueError(f"human {h.id!r}: after_last_goal must be 'stop' or 'loop'")
        if not (h.speed_mps > 0 and h.radius_m > 0):
            raise ValueError(f"human {h.id!r}: speed and radius must be positive")
        if h.wait_s and (len(h.wait_s) != len(h.goals) or min(h.wait_s) < 0):
            raise ValueError(f"human {h.id!r}: wait_s needs one non-negative value per goal")


def _leaders(humans: Sequence[SimHuman]) -> tuple[np.ndarray, np.ndarray]:
    """(H,) index of each human's companion (itself if none) and of the head of its group."""
    index = {h.id: i for i, h in enumerate(humans)}
    beside = np.array([index[h.companion] if h.companion else i for i, h in enumerate(humans)], dtype=int)
    head = beside.copy()
    for _ in range(len(humans)):
        head = beside[head]
    if np.any(beside[head] != head):
        raise ValueError("companions form a loop: somebody must lead")
    return beside, head


def _right(e: np.ndarray) -> np.ndarray:
    return np.column_stack([e[:, 1], -e[:, 0]])


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.linalg.norm(v, axis=-1)
    return v / np.maximum(norm, 1e-9)[..., None], norm


class Crowd:
    """Simulated humans; ``positions`` and ``velocities`` are (H, 2) arrays, in the order of ``ids``."""

    def __init__(
        self,
        humans: Iterable[SimHuman | tuple],
        arena: tuple[tuple[float, float], tuple[float, float]],
        obstacles: Sequence[Box2] = (),
        seed: int | None = 0,
        params: SocialForceParams = SocialForceParams(),
        *,
        floor_z: float = 0.0,
    ) -> None:
        self.humans = [_as_human(h) for h in humans]
        _check(self.humans)
        self.params = params
        self.ids = [h.id for h in self.humans]
        (x0, y0), (x1, y1) = arena
        self.arena_min = np.array([x0, y0], dtype=float)
        self.arena_max = np.array([x1, y1], dtype=float)
        self.boxes = np.ascontiguousarray(boxes_array(obstacles))
        self.floor_z = float(floor_z)
        n = len(self.humans)
        self.radius = np.array([h.radius_m for h in self.humans], dtype=float)
        self.beside, self.head = _leaders(self.humans)
        self.follows = self.head != np.arange(n)
        # A companion keeps its partner's pace (and, through the head of the group, their route).
        self.speed = np.array([h.speed_mps for h in self.humans], dtype=float)[self.head]
        self.same_group = (self.head[:, None] == self.head[None, :]) & ~np.eye(n, dtype=bool)
        self.positions = np.array([h.start for h in self.humans], dtype=float).reshape(n, 2)
        # People given the same start (a door several come in by) stand side by side from the first
        # step: separated now, their first step does not carry the separation as a jump in velocity.
        resolve_contacts(self.positions, self.radius, np.zeros((0, 2)), np.zeros(0), self.boxes,
                         self.arena_min, self.arena_max, 100)
        self.velocities = np.zeros((n, 2))
        self.goal_index = np.zeros(n, dtype=int)
        self.goals_reached = np.zeros(n, dtype=int)
        self.at_goal = np.zeros(n, dtype=bool)  # stopped at the last goal for good
        self.waiting = np.zeros(n, dtype=bool)  # standing at a goal until wait_until
        self.wait_until = np.full(n, -np.inf)
        self.spot = self.positions.copy()  # where a standing person stands: the goal, or beside it if taken
        self.off_spot_since = np.full(n, np.inf)  # standing, but pushed off their spot since then
        self.time = 0.0
        self.contacts_resolved = 0
        self.rng = np.random.default_rng(seed)
        self.priority = self.rng.permutation(n)
        self.yield_until = np.full(n, -np.inf)
        self._build_routes()
        self.passages = self.grid.passages(params.passage_width_m, params.passage_drone_near_m)
        self.passage_wait = np.zeros(n, dtype=bool)  # waiting before a passage a drone is in
        self.passage_label = np.zeros(n, dtype=np.int64)  # which passage
        self.passage_spot = self.positions.copy()  # where they wait: aside of their way
        self.passage_since = np.full(n, np.inf)
        self.impatient_until = np.full(n, -np.inf)  # waited long enough: no more waiting till then
        self.progress = self.speed.copy()  # smoothed rate (m/s) at which the route ahead shrinks
        self._route_row = self._goal_rows()
        self._route_left = self.grid.sample(self.positions, self.goal_field[self._route_row])[0]
        self._last_dt = 0.0
        self.facing = self._initial_facing()
        self.side = np.ones(n)
        self._update_companion_sides()

    def _build_routes(self) -> None:
        """Goal tables (every human's goals end to end; a companion's are its group head's) and their fields."""
        n = len(self.humans)
        own = [h if not f else self.humans[g] for h, f, g in zip(self.humans, self.follows, self.head)]
        counts = np.array([len(h.goals) for h in own], dtype=int)
        self.goal_offset = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int) if n else np.zeros(0, int)
        self.goal_count = counts
        self.goal_table = np.array([g for h in own for g in h.goals], dtype=float).reshape(-1, 2)
        self.goal_wait = np.array([w for h in own for w in (h.wait_s or (0.0,) * len(h.goals))], dtype=float)
        self.loops = np.array([h.after_last_goal == "loop" for h in own], dtype=bool)
        body = float(self.radius.max()) if n else 0.25
        self.grid = room_grid(self.arena_min, self.arena_max, self.boxes, body, self.params.nav)
        self.goal_field = np.array([self.grid.field_index(tuple(g)) for g in self.goal_table], dtype=int)

    def _initial_facing(self) -> np.ndarray:
        rows = self._goal_rows()
        e = self.grid.sample(self.positions, self.goal_field[rows])[1]
        e[np.linalg.norm(e, axis=1) < 0.5] = (1.0, 0.0)
        return e

    def _update_companion_sides(self) -> None:
        """``side`` +1: a companion walks on its partner's right, -1: on the left; the side it is on.

        Re-read every step, so that when the pair turns round the one on the right becomes the one
        on the left instead of crossing over; while in single file (behind) it keeps its side."""
        offset = self.positions - self.positions[self.beside]
        f = self.facing[self.beside]
        left_of = f[:, 0] * offset[:, 1] - f[:, 1] * offset[:, 0]
        clear = np.abs(left_of) > 0.25 * self.params.companion_spacing_m
        self.side = np.where(clear, np.where(left_of > 0, -1.0, 1.0), self.side)

    @classmethod
    def from_fleet(cls, fleet: "Fleet", seed: int | None = None,
                   params: SocialForceParams = SocialForceParams()) -> "Crowd":
        humans = [
            SimHuman(h.id, h.start, tuple(h.goals), h.speed_mps, h.radius_m,
                     h.after_last_goal, tuple(h.wait_s or ()), h.companion)
            for h in fleet.humans
        ]
        arena = ((fleet.arena.min[0], fleet.arena.min[1]), (fleet.arena.max[0], fleet.arena.max[1]))
        obstacles = [((o.min[0], o.min[1]), (o.max[0], o.max[1])) for o in fleet.obstacles]
        return cls(humans, arena, obstacles, fleet.sim.seed if seed is None else seed, params,
                   floor_z=fleet.arena.min[2])

    def _goal_rows(self) -> np.ndarray:
        return self.goal_offset + self.goal_index

    @property
    def current_goals(self) -> np.ndarray:
        """(H, 2) the goal each human is walking to (or standing at)."""
        return self.goal_table[self._goal_rows()].reshape(-1, 2)

    def _is_last(self, rows: np.ndarray) -> np.ndarray:
        return rows - self.goal_offset == self.goal_count - 1

    def _arrivals(self, rows: np.ndarray) -> np.ndarray:
        """Who reaches their goal now: within the tolerance of it, or as near as they can get.

        A goal somebody already stands at is taken: a newcomer who comes within ``queue_gap_m``
        of them (or of the last of a cluster standing there) stops where it is (its ``spot``)
        instead of pushing in for ever. So does anyone held up within ``blocked_goal_m`` of
        their goal (by a drone parked on it, say): their route progress has stalled."""
        p = self.params
        goals = self.goal_table[rows]
        dist = np.linalg.norm(self.positions - goals, axis=1)
        candidates = ~self.at_goal & ~self.waiting & ~self.follows
        self.spot[candidates] = goals[candidates]
        arrived = candidates & (dist < p.goal_tolerance_m)
        stalled = candidates & ~arrived & (dist < p.blocked_goal_m) & (self.progress < p.stuck_fraction * self.speed)
        arrived |= stalled
        standing = np.flatnonzero(self.at_goal | self.waiting)
        self.spot[stalled] = self.passages.clear_spot(self.positions[stalled], self.spot[standing])
        walkers = np.flatnonzero(candidates & ~arrived)
        if len(standing) and len(walkers):
            there = self.positions[standing][None, :, :]
            same_goal = np.all(goals[standing][None, :, :] == goals[walkers][:, None, :], axis=2)
            reach = self.radius[standing][None, :] + self.radius[walkers][:, None] + p.queue_gap_m
            close = np.linalg.norm(there - self.positions[walkers][:, None, :], axis=2) < reach
            blocked = walkers[(same_goal & close).any(axis=1)]
            arrived[blocked] = True
            # Beside them, but not in a passage's mouth: the queue would block it for good.
            self.spot[blocked] = self.passages.clear_spot(self.positions[blocked], self.spot[standing])
        return np.flatnonzero(arrived)

    def _advance_goals(self) -> None:
        """Arrive, stand, walk on: the heads of groups do; companions share their head's progress."""
        rows = self._goal_rows()
        for i in self._arrivals(rows):
            self.goals_reached[i] += 1
            if self._is_last(rows)[i] and not self.loops[i]:
                self.at_goal[i] = True
            elif self.goal_wait[rows[i]] > 0:
                self.waiting[i] = True
                self.wait_until[i] = self.time + self.goal_wait[rows[i]]
            else:
                self.goal_index[i] = (self.goal_index[i] + 1) % self.goal_count[i]
        self._give_up_lost_spots()
        done = self.waiting & (self.time >= self.wait_until) & ~self.follows
        self.waiting[done] = False
        self.goal_index[done] = (self.goal_index[done] + 1) % self.goal_count[done]
        for state in (self.goal_index, self.goals_reached, self.at_goal, self.waiting, self.wait_until):
            state[self.follows] = state[self.head[self.follows]]

    def _give_up_lost_spots(self) -> None:
        """Standing people kept off their spot for ``spot_give_up_s`` stand where they are (clear of passages)."""
        p = self.params
        standing = (self.at_goal | self.waiting) & ~self.follows
        off = standing & (np.linalg.norm(self.positions - self.spot, axis=1) > p.spot_slack_m)
        self.off_spot_since[~off] = np.inf
        self.off_spot_since[off] = np.minimum(self.off_spot_since[off], self.time)
        lost = off & (self.time - self.off_spot_since >= p.spot_give_up_s)
        if lost.any():  # where they are, but not in a passage's mouth (sim.passages)
            others = np.flatnonzero(standing & ~lost)
            self.spot[lost] = self.passages.clear_spot(self.positions[lost], self.spot[others])
            self.off_spot_since[lost] = np.inf

    def _desired_velocity(self, rows: np.ndarray, route: np.ndarray) -> np.ndarray:
        """(H, 2) the velocity each person would walk at alone: route (unit, from the field), pace,
        braking, holding a spot."""
        p = self.params
        standing = self.at_goal | self.waiting
        target = np.where(standing[:, None], self.spot, self.goal_table[rows])
        to_goal, dist = _unit(target - self.positions)
        # Standing, or the last two cells: straight at the spot (the field only resolves it to a cell).
        near = standing | (dist < 2 * self.grid.h) | (np.linalg.norm(route, axis=1) < 0.5)
        route[near] = to_goal[near]
        stands_there = standing | (self.goal_wait[rows] > 0) | (self._is_last(rows) & ~self.loops)
        # Closing in on the spot at dist / (2 tau): the drive then settles damped (ratio 0.7), without circling.
        braking = np.minimum(np.sqrt(2 * p.stopping_decel_mps2 * dist), dist / (2 * p.relaxation_s))
        speed = np.where(stands_there, np.minimum(self.speed, braking), self.speed)
        desired = speed[:, None] * route
        yielding = self.time < self.yield_until
        if yielding.any():
            back_right = _unit(_right(route[yielding]) - route[yielding])[0]
            desired[yielding] = (self.params.yield_speed_fraction * speed[yielding])[:, None] * back_right
        if self.follows.any():
            desired[self.follows] = self._companion_velocity(route, speed)
        w = self.passage_wait
        if w.any():
            to_spot, dist = _unit(self.passage_spot[w] - self.positions[w])
            braking = np.minimum(np.sqrt(2 * p.stopping_decel_mps2 * dist), dist / (2 * p.relaxation_s))
            desired[w] = np.minimum(self.speed[w], braking)[:, None] * to_spot
        return desired

    def _wait_for_passages(self, route: np.ndarray, flying_xy: np.ndarray) -> None:
        """Who waits before a narrow passage a flying drone is in, and where (``passage_*`` parameters)."""
        p = self.params
        busy = np.setdiff1d(self.passages.near_label_at(flying_xy), [0])
        ahead = self.passages.label_at(self.positions + p.passage_lookahead_m * route)
        passage = np.where(self.passage_wait, self.passage_label, ahead)
        free = ~self.at_goal & ~self.waiting & (self.time >= self.impatient_until)
        wants = free & np.isin(passage, busy) & (self.passages.label_at(self.positions) != passage)
        start = wants & ~self.passage_wait
        if start.any():
            self.passage_spot[start] = self._aside(start, route, passage[start])
            self.passage_since[start] = self.time
            self.passage_label[start] = passage[start]
        tired = wants & (self.time - self.passage_since > p.passage_patience_s)
        self.impatient_until[tired] = self.time + p.passage_patience_s
        self.passage_wait = wants & ~tired

    def _aside(self, who: np.ndarray, route: np.ndarray, passage: np.ndarray) -> np.ndarray:
        """Where each of ``who`` waits: beside the passage's mouth, out of its flow (people wait at a door
        for somebody to come out, not in front of it); else a step to the right of their way, else the
        left, else where they are."""
        p = self.params
        here = self.positions[who]
        spot, placed = here.copy(), np.zeros(len(here), dtype=bool)
        beside = self.passages.beside_mouth(here, passage, p.passage_aside_m)
        candidates = [beside] + [here + side * p.passage_aside_m * _right(route[who]) for side in (1.0, -1.0)]
        for candidate in candidates:
            ok = (~placed & (self.grid.clearance_at(candidate) > self.radius[who] + 0.1)
                  & (self.passages.label_at(candidate) == 0))
            spot[ok], placed = candidate[ok], placed | ok
        return spot

    def _companion_velocity(self, route: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Companions: the head's pace the partner's way, plus a pull toward their slot by the partner."""
        p = self.params
        f = np.flatnonzero(self.follows)
        partner = self.beside[f]
        ahead = self.facing[partner]
        slot = self.positions[partner] + (self.side[f] * p.companion_spacing_m)[:, None] * _right(ahead)
        # No room beside the partner (a doorway, a narrow passage): fall in behind them.
        tight = self.grid.clearance_at(slot) < self.radius[f] + 0.05
        slot[tight] = self.positions[partner][tight] - p.companion_spacing_m * ahead[tight]
        # The partner's direction, not the companion's own route: two routes may part round an obstacle.
        desired = speed[self.head[f], None] * route[partner] + p.companion_gain_per_s * (slot - self.positions[f])
        direction, magnitude = _unit(desired)
        return direction * np.minimum(magnitude, p.max_speed_factor * self.speed[f])[:, None]

    def _robots(self, robot_positions) -> tuple[np.ndarray, np.ndarray]:
        """The robots (M, 2 or 3) and which of them stand on the floor (M,)."""
        robots = np.zeros((0, 3))
        if robot_positions is not None and len(robot_positions):
            robots = np.asarray(robot_positions, dtype=float).reshape(len(robot_positions), -1)
        # Without an altitude a drone counts as flying: avoided, but not a wall.
        if robots.shape[1] < 3:
            return robots, np.zeros(len(robots), bool)
        return robots, robots[:, 2] - self.floor_z < self.params.parked_below_m

    def _forces(self, e: np.ndarray, walking: np.ndarray, robots: np.ndarray,
                parked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Social forces (people, drones, walls; ``sim.social``) and the (P, 2) drones standing on the floor."""
        p = self.params
        accel = social_accel(
            self.positions, self.radius, np.ascontiguousarray(e), walking, self.same_group,
            np.ascontiguousarray(robots[:, :2]),
            np.where(parked, p.parked_strength_mps2, p.robot_strength_mps2),
            np.where(parked, p.parked_range_m, p.robot_range_m), p.robot_radius_m,
            self.boxes, self.arena_min, self.arena_max,
            p.human_strength_mps2, p.human_range_m, p.companion_range_m, p.anisotropy, p.side_step,
            p.wall_strength_mps2, p.wall_range_m)
        return accel, np.ascontiguousarray(robots[parked, :2])

    def step(self, dt: float, robot_positions: np.ndarray | None = None) -> None:
        """Advance the crowd by ``dt`` seconds; robots (M, 2 or 3; z decides parked or flying) push humans away."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt}")
        if not self.humans:
            self.time += dt
            return
        p = self.params
        self._advance_goals()
        rows = self._goal_rows()
        left, route = self.grid.sample(self.positions, self.goal_field[rows])
        self._track_progress(rows, left)
        robots, parked = self._robots(robot_positions)
        self._wait_for_passages(route, robots[~parked, :2])
        desired = self._desired_velocity(rows, route)
        direction, desired_speed = _unit(desired)
        walking = desired_speed > p.facing_speed_mps
        e = np.where(walking[:, None], direction, self.facing)
        push, parked = self._forces(e, walking, robots, parked)
        accel = (desired - self.velocities) / p.relaxation_s + push
        self._start_yielding(e, walking)
        if p.noise_mps2 > 0:
            accel += self.rng.normal(0.0, p.noise_mps2, size=accel.shape)
        self._move(dt, accel, parked)
        self._last_dt = dt
        self.time += dt

    def _track_progress(self, rows: np.ndarray, left: np.ndarray) -> None:
        """Smooth the rate at which each person's travel time ``left`` to the goal shrinks over the last step
        (about their speed when free)."""
        p = self.params
        dt = max(self._last_dt, 1e-9)
        with np.errstate(invalid="ignore"):
            rate = np.clip((self._route_left - left) / dt, -2 * self.speed, 2 * self.speed)
        # A new goal, an unreachable one, or a yield under way: no verdict yet.
        fresh = (rows != self._route_row) | ~np.isfinite(rate) | (self.time < self.yield_until) | (self._last_dt == 0)
        rate = np.where(fresh, self.speed, rate)
        self.progress = np.where(fresh, self.speed,
                                 self.progress + min(1.0, dt / p.progress_s) * (rate - self.progress))
        self._route_left, self._route_row = left, rows

    def _start_yielding(self, e: np.ndarray, walking: np.ndarray) -> None:
        p = self.params
        yielding = self.time < self.yield_until
        stuck = walking & ~yielding & ~self.follows & (self.progress < p.stuck_fraction * self.speed)
        if not stuck.any():
            return
        i = np.flatnonzero(stuck)
        to_other, dist = _unit(self.positions[None, :, :] - self.positions[i, None, :])  # i to j
        in_front = np.einsum("ijk,ik->ij", to_other, e[i]) > 0.5
        head_on = e[i] @ e.T < -0.5
        passing = walking & ~yielding & ~self.at_goal & ~self.waiting
        oncoming = (dist < p.yield_range_m) & in_front & head_on & passing[None, :] & ~self.same_group[i]
        gives_way = i[(oncoming & (self.priority[None, :] > self.priority[i, None])).any(axis=1)]
        self.yield_until[gives_way] = self.time + p.yield_s

    def _move(self, dt: float, accel: np.ndarray, parked: np.ndarray) -> None:
        p = self.params
        direction, speed = _unit(self.velocities + dt * accel)
        velocities = direction * np.minimum(speed, p.max_speed_factor * self.speed)[:, None]
        before = self.positions.copy()
        self.positions = np.ascontiguousarray(self.positions + dt * velocities)
        self.contacts_resolved += resolve_contacts(
            self.positions, self.radius, parked, np.full(len(parked), p.robot_radius_m), self.boxes,
            self.arena_min, self.arena_max, p.contact_sweeps)
        # What the constraint took away is not velocity the body keeps; what it added (a shove) is,
        # up to the speed cap (a body separated from a drone landing on it does not fly off).
        direction, speed = _unit((self.positions - before) / dt)
        self.velocities = direction * np.minimum(speed, p.max_speed_factor * self.speed)[:, None]
        moving = speed > p.facing_speed_mps
        self.facing[moving] = direction[moving]
        self._update_companion_sides()
