"""A family of generated rooms: every scene a seeded, validated fleet file.

``generate(kind, seed)`` draws one scene of a kind from ``random.Random(seed)``:

- ``open``: an open room with pillars (size, pillar count and places vary);
- ``two_rooms``: two rooms joined by one doorway in a wall of obstacle boxes;
- ``corridor``: a corridor between two rooms;
- ``plaza``: a crowded plaza the size of the paper's (``deploy/paper.toml``), 10+ people.

Every scene has landing pads (robots' starts and goals, on the floor) in the
rooms' corners and along their walls, 3-6 robots whose straight routes cross
another robot's (and, with a doorway or corridor, lead from one room to the
other, both ways), the doors people use as the predictor's candidate goals,
and people of four roles: crossers (door to door, a few times), standers (who
walk to a door, next to a pad or into the passage and stand there for a while,
or for good), runners (2-3 m/s) and pairs (one walks beside the other). A
person stands for good only where the robots can still get by (never in the
doorway or the corridor): a mission no robot can finish measures nothing.

A draw that breaks a rule (a fleet that fails ``Fleet.model_validate``, routes
that do not cross) is drawn again from the same generator, at most
``MAX_DRAWS`` times, so a seed always gives the same scene.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any, Callable

from pydantic import ValidationError

from scaffold_agents.runtime.config import Fleet

Point = tuple[float, float]
MAX_DRAWS = 200
DOOR_INSET_M = 0.5  # a door's point: where a person stands in it, just inside the room
WALL_M = 0.2  # thickness of a dividing wall
ROBOT_TYPE = {"mass_kg": 0.032, "planner_speed_mps": 0.4, "max_tilt_rad": 0.2, "thrust_min_mps2": 7.81,
              "thrust_max_mps2": 11.81, "disturbance_velocity_mps": 0.2, "disturbance_accel_mps2": 0.1}
ZENOH = {"mode": "client", "connect": ["tcp/127.0.0.1:7447"], "router": "tcp/127.0.0.1:7447"}


@dataclass(frozen=True)
class Rect:
    x0: float
    y0: float
    x1: float
    y1: float

    def contains(self, p: Point, margin: float = 0.0) -> bool:
        return self.x0 + margin <= p[0] <= self.x1 - margin and self.y0 + margin <= p[1] <= self.y1 - margin

    @property
    def centre(self) -> Point:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)


@dataclass(frozen=True)
class PeopleSettings:
    """Who walks a scene: counts, speeds and how long standers stand."""

    count: tuple[int, int] = (4, 6)
    walk_mps: tuple[float, float] = (0.9, 1.4)
    run_mps: tuple[float, float] = (2.0, 3.0)
    crossings: tuple[int, int] = (2, 3)
    stand_s: tuple[float, float] = (8.0, 25.0)
    for_good_probability: float = 0.35
    loop_probability: float = 0.25
    # Roles after the first three (one stander, one runner, one pair are always there).
    role_weights: tuple[tuple[str, float], ...] = (("crosser", 0.4), ("stander", 0.3), ("runner", 0.15), ("pair", 0.15))


@dataclass(frozen=True)
class SceneSettings:
    """What every kind shares: robots, pads, the planner and the timeout rule."""

    robots: tuple[int, int] = (3, 5)
    pad_inset_m: float = 0.8  # pads this far from the walls
    pad_step_m: float = 1.6  # candidate pads along a wall this far apart
    pad_clear_of_doors_m: float = 2.0
    pad_clear_of_obstacles_m: float = 0.7
    min_route_fraction: float = 0.45  # of the arena's diagonal (rooms without a passage)
    planner_resolution_m: float = 0.25
    p_th: float = 0.05
    people: PeopleSettings = PeopleSettings()
    # mission_timeout_s = factor x the longest straight flight + extra (at least the minimum).
    timeout_factor: float = 2.0
    timeout_extra_s: float = 15.0
    timeout_min_s: float = 75.0


@dataclass(frozen=True)
class OpenSettings:
    size_m: tuple[float, float] = (8.0, 12.0)
    pillars: tuple[int, int] = (1, 4)
    pillar_m: tuple[float, float] = (0.4, 0.8)
    doors: tuple[int, int] = (6, 8)
    scene: SceneSettings = SceneSettings(robots=(3, 6))


@dataclass(frozen=True)
class TwoRoomsSettings:
    room_width_m: tuple[float, float] = (5.0, 7.0)
    depth_m: tuple[float, float] = (6.0, 9.0)
    gap_m: tuple[float, float] = (1.2, 1.6)
    doors_per_room: tuple[int, int] = (2, 3)
    scene: SceneSettings = SceneSettings(robots=(3, 5), pad_step_m=1.3, pad_clear_of_doors_m=1.6)


@dataclass(frozen=True)
class CorridorSettings:
    room_width_m: tuple[float, float] = (4.5, 6.0)
    depth_m: tuple[float, float] = (5.5, 7.5)
    length_m: tuple[float, float] = (3.0, 5.0)
    width_m: tuple[float, float] = (1.4, 2.0)
    doors_per_room: tuple[int, int] = (2, 3)
    scene: SceneSettings = SceneSettings(robots=(3, 4), pad_step_m=1.3, pad_clear_of_doors_m=1.6)


@dataclass(frozen=True)
class PlazaSettings:
    width_m: tuple[float, float] = (22.0, 28.0)
    depth_m: tuple[float, float] = (17.0, 22.0)
    fountain_m: tuple[float, float] = (2.5, 3.5)
    planters: tuple[int, int] = (2, 3)
    entrances: tuple[int, int] = (10, 12)
    scene: SceneSettings = SceneSettings(
        robots=(4, 6), pad_inset_m=1.0, pad_step_m=2.5, pad_clear_of_doors_m=2.5, min_route_fraction=0.35,
        planner_resolution_m=0.5, p_th=0.1, people=PeopleSettings(count=(10, 14)))


@dataclass(frozen=True)
class Layout:
    """A kind's room before robots and people: what the shared drawing needs to know.

    ``rooms``: pads are drawn along these rectangles' walls, and with ``passage`` set every
    robot flies from one room to another; ``doors``: (point, room index); ``stand``: where
    people stand, by place (``for_good``: the places where standing for good still leaves a
    way through).
    """

    size: Point
    height_m: float
    obstacles: tuple[tuple[str, Point, Point], ...]
    rooms: tuple[Rect, ...]
    doors: tuple[tuple[Point, int], ...]
    stand: dict[str, tuple[Point, ...]] = field(default_factory=dict)
    for_good: frozenset[str] = frozenset({"door", "pad", "plaza"})
    passage: bool = False


def _u(rng: random.Random, bounds: tuple[float, float], digits: int = 2) -> float:
    return round(rng.uniform(*bounds), digits)


def _dist(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _free(p: Point, obstacles, size: Point, margin: float) -> bool:
    """Inside the arena and at least ``margin`` from every obstacle box (and the walls)."""
    if not (margin <= p[0] <= size[0] - margin and margin <= p[1] <= size[1] - margin):
        return False
    return all(not (lo[0] - margin <= p[0] <= hi[0] + margin and lo[1] - margin <= p[1] <= hi[1] + margin)
               for _, lo, hi in obstacles)


def _wall_point(rect: Rect, wall: str, along: float) -> Point:
    """A door's point on ``wall`` ("W", "E", "S", "N") of ``rect``, ``along`` in [0, 1]."""
    if wall in ("W", "E"):
        y = rect.y0 + 1.0 + along * (rect.y1 - rect.y0 - 2.0)
        return (rect.x0 + DOOR_INSET_M if wall == "W" else rect.x1 - DOOR_INSET_M, round(y, 2))
    x = rect.x0 + 1.0 + along * (rect.x1 - rect.x0 - 2.0)
    return (round(x, 2), rect.y0 + DOOR_INSET_M if wall == "S" else rect.y1 - DOOR_INSET_M)


def _doors(rng: random.Random, rect: Rect, walls: tuple[str, ...], count: int, room: int,
           min_gap_m: float = 2.0) -> list[tuple[Point, int]]:
    """``count`` doors on ``walls`` of ``rect``, every wall named at least once while count allows."""
    doors: list[tuple[Point, int]] = []
    order = list(walls) + [rng.choice(walls) for _ in range(max(0, count - len(walls)))]
    for wall in order[:count]:
        for _ in range(50):
            p = _wall_point(rect, wall, rng.random())
            if all(_dist(p, q) >= min_gap_m for q, _ in doors):
                doors.append((p, room))
                break
    return doors


def _open(rng: random.Random, s: OpenSettings) -> Layout:
    w, h = _u(rng, s.size_m, 1), _u(rng, s.size_m, 1)
    room = Rect(0.0, 0.0, w, h)
    doors = _doors(rng, room, ("W", "E", "S", "N"), rng.randint(*s.doors), 0)
    pillars: list[tuple[str, Point, Point]] = []
    for k in range(rng.randint(*s.pillars)):
        for _ in range(50):
            side = _u(rng, s.pillar_m)
            c = (_u(rng, (2.2, w - 2.2)), _u(rng, (2.2, h - 2.2)))
            clear = all(_dist(c, ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2)) > 2.0 for _, lo, hi in pillars)
            if clear and all(_dist(c, d) > 2.0 for d, _ in doors):
                pillars.append((f"pillar{k + 1}", (round(c[0] - side / 2, 2), round(c[1] - side / 2, 2)),
                                (round(c[0] + side / 2, 2), round(c[1] + side / 2, 2))))
                break
    return Layout((w, h), 2.5, tuple(pillars), (room,), tuple(doors), {"door": tuple(d for d, _ in doors)})


def _two_rooms(rng: random.Random, s: TwoRoomsSettings) -> Layout:
    w1, w2, h = _u(rng, s.room_width_m, 1), _u(rng, s.room_width_m, 1), _u(rng, s.depth_m, 1)
    gap, y = _u(rng, s.gap_m), _u(rng, (2.0, h - 2.0))
    x = w1  # the wall's west face
    wall = (("wall_s", (x, 0.0), (x + WALL_M, round(y - gap / 2, 2))),
            ("wall_n", (x, round(y + gap / 2, 2)), (x + WALL_M, h)))
    left, right = Rect(0.0, 0.0, w1, h), Rect(x + WALL_M, 0.0, x + WALL_M + w2, h)
    doorway = (round(x + WALL_M / 2, 2), y)
    doors = (_doors(rng, left, ("W", "S", "N"), rng.randint(*s.doors_per_room), 0)
             + _doors(rng, right, ("E", "S", "N"), rng.randint(*s.doors_per_room), 1) + [(doorway, -1)])
    beside = ((round(x - 0.6, 2), y), (round(x + WALL_M + 0.6, 2), y))
    stand = {"door": tuple(d for d, r in doors if r >= 0), "passage": (doorway, *beside)}
    return Layout((round(x + WALL_M + w2, 2), h), 2.5, wall, (left, right), tuple(doors), stand, passage=True)


def _corridor(rng: random.Random, s: CorridorSettings) -> Layout:
    w1, w2, h = _u(rng, s.room_width_m, 1), _u(rng, s.room_width_m, 1), _u(rng, s.depth_m, 1)
    length, width = _u(rng, s.length_m, 1), _u(rng, s.width_m)
    y = _u(rng, (h / 2 - 0.8, h / 2 + 0.8))
    x0, x1 = w1, round(w1 + length, 2)
    blocks = (("block_s", (x0, 0.0), (x1, round(y - width / 2, 2))),
              ("block_n", (x0, round(y + width / 2, 2)), (x1, h)))
    left, right = Rect(0.0, 0.0, x0, h), Rect(x1, 0.0, round(x1 + w2, 2), h)
    mouths = [((x0, y), -1), ((x1, y), -1)]
    doors = (_doors(rng, left, ("W", "S", "N"), rng.randint(*s.doors_per_room), 0)
             + _doors(rng, right, ("E", "S", "N"), rng.randint(*s.doors_per_room), 1) + mouths)
    inside = tuple((round(x0 + f * length, 2), round(y + rng.uniform(-0.3, 0.3) * width / 2, 2))
                   for f in (0.25, 0.5, 0.75))
    stand = {"door": tuple(d for d, r in doors if r >= 0), "passage": inside}
    return Layout((right.x1, h), 2.5, blocks, (left, right), tuple(doors), stand, passage=True)


def _plaza(rng: random.Random, s: PlazaSettings) -> Layout:
    w, h = _u(rng, s.width_m, 1), _u(rng, s.depth_m, 1)
    room = Rect(0.0, 0.0, w, h)
    doors = _doors(rng, room, ("W", "E", "S", "N"), rng.randint(*s.entrances), 0, min_gap_m=3.0)
    side = _u(rng, s.fountain_m)
    c = (_u(rng, (w / 2 - 2, w / 2 + 2)), _u(rng, (h / 2 - 2, h / 2 + 2)))
    features = [("fountain", (round(c[0] - side / 2, 2), round(c[1] - side / 2, 2)),
                 (round(c[0] + side / 2, 2), round(c[1] + side / 2, 2)))]
    sizes = ([("planter", (2.0, 3.0), (0.8, 1.2)) for _ in range(rng.randint(*s.planters))]
             + [("kiosk", (1.2, 1.8), None)])
    for k, (name, a, b) in enumerate(sizes):
        for _ in range(50):
            dx = _u(rng, a)
            dy = _u(rng, b) if b else dx
            dx, dy = (dx, dy) if rng.random() < 0.5 else (dy, dx)
            lo = (_u(rng, (3.0, w - 3.0 - dx)), _u(rng, (3.0, h - 3.0 - dy)))
            box = (lo, (round(lo[0] + dx, 2), round(lo[1] + dy, 2)))
            centre = ((box[0][0] + box[1][0]) / 2, (box[0][1] + box[1][1]) / 2)
            if _free(centre, features, (w, h), max(dx, dy) / 2 + 2.0) and all(_dist(centre, d) > 4.0 for d, _ in doors):
                features.append((f"{name}{k + 1}" if name == "planter" else name, *box))
                break
    lo, hi = features[0][1], features[0][2]
    gather = ((round(lo[0] - 0.6, 2), round(c[1], 2)), (round(hi[0] + 0.6, 2), round(c[1], 2)),
              (round(c[0], 2), round(lo[1] - 0.6, 2)))
    stand = {"door": tuple(d for d, _ in doors), "plaza": gather}
    return Layout((w, h), 3.0, tuple(features), (room,), tuple(doors), stand)


KINDS: dict[str, tuple[Callable, Any]] = {
    "open": (_open, OpenSettings()),
    "two_rooms": (_two_rooms, TwoRoomsSettings()),
    "corridor": (_corridor, CorridorSettings()),
    "plaza": (_plaza, PlazaSettings()),
}


def segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    """True if segment ab properly crosses segment cd (touching ends do not count)."""
    def turn(p: Point, q: Point, r: Point) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2, d3, d4 = turn(c, d, a), turn(c, d, b), turn(a, b, c), turn(a, b, d)
    return d1 * d2 < 0 and d3 * d4 < 0


def _pads(layout: Layout, s: SceneSettings) -> list[tuple[Point, int]]:
    """Pad places in every room's corners and along its walls, clear of doors and obstacles."""
    pads: list[tuple[Point, int]] = []
    for r, room in enumerate(layout.rooms):
        lo_x, lo_y = room.x0 + s.pad_inset_m, room.y0 + s.pad_inset_m
        hi_x, hi_y = room.x1 - s.pad_inset_m, room.y1 - s.pad_inset_m
        xs = [lo_x + k * s.pad_step_m for k in range(int((hi_x - lo_x) / s.pad_step_m) + 1)] + [hi_x]
        ys = [lo_y + k * s.pad_step_m for k in range(int((hi_y - lo_y) / s.pad_step_m) + 1)] + [hi_y]
        ring = [(x, y) for x in xs for y in (lo_y, hi_y)] + [(x, y) for y in ys[1:-1] for x in (lo_x, hi_x)]
        for x, y in ring:
            p = (round(x, 2), round(y, 2))
            if (_free(p, layout.obstacles, layout.size, s.pad_clear_of_obstacles_m)
                    and all(_dist(p, d) >= s.pad_clear_of_doors_m for d, _ in layout.doors)
                    and all(_dist(p, q) >= 1.2 for q, _ in pads)):
                pads.append((p, r))
    return pads


def _routes(rng: random.Random, layout: Layout, pads: list[tuple[Point, int]], n: int,
            s: SceneSettings) -> list[tuple[Point, Point]] | None:
    """``n`` start-goal pairs on distinct pads, each straight route crossing another's."""
    diagonal = math.hypot(*layout.size)
    by_room = [[p for p, r in pads if r == k] for k in range(len(layout.rooms))]
    for _ in range(MAX_DRAWS):
        if layout.passage:  # some fly from room 0 to room 1, the others back: they meet in the passage
            east = rng.randint(1, n - 1)
            if min(len(by_room[0]), len(by_room[1])) < n:
                return None
            west_pads, east_pads = rng.sample(by_room[0], n), rng.sample(by_room[1], n)
            routes = [(west_pads[k], east_pads[k]) for k in range(east)]
            routes += [(east_pads[k], west_pads[k]) for k in range(east, n)]
        else:
            if len(pads) < 2 * n:
                return None
            chosen = rng.sample([p for p, _ in pads], 2 * n)
            routes = list(zip(chosen[:n], chosen[n:]))
            if any(_dist(a, b) < s.min_route_fraction * diagonal for a, b in routes):
                continue
        if all(any(segments_cross(*routes[i], *routes[j]) for j in range(n) if j != i) for i in range(n)):
            return routes
    return None


def _side(p: Point, size: Point) -> int:
    """The arena wall a point is nearest: 0 west, 1 east, 2 south, 3 north."""
    distances = [p[0], size[0] - p[0], p[1], size[1] - p[1]]
    return min(range(4), key=lambda k: distances[k])


def _other_door(rng: random.Random, layout: Layout, start: tuple[Point, int]) -> Point:
    """A door to cross to: in the other room (mostly, where there is one), else on another wall."""
    outer = [d for d in layout.doors if d[1] >= 0 and d[0] != start[0]]
    if layout.passage and rng.random() < 0.75:
        pool = [d for d, r in outer if r != start[1]]
    else:
        pool = [d for d, r in outer if _side(d, layout.size) != _side(start[0], layout.size)]
    return rng.choice(pool or [d for d, _ in outer])


def _near_pad(rng: random.Random, layout: Layout, goals: list[Point]) -> Point | None:
    """A spot half a metre to a metre from one of the robots' goal pads, toward the room."""
    for pad in rng.sample(goals, len(goals)):
        room = min(layout.rooms, key=lambda r: _dist(r.centre, pad))
        cx, cy = room.centre
        norm = max(_dist(pad, (cx, cy)), 1e-6)
        reach = rng.uniform(0.5, 0.9)
        spot = (round(pad[0] + (cx - pad[0]) / norm * reach, 2), round(pad[1] + (cy - pad[1]) / norm * reach, 2))
        if _free(spot, layout.obstacles, layout.size, 0.35):
            return spot
    return None


def _roles(rng: random.Random, s: PeopleSettings) -> list[str]:
    """One stander, one runner and one pair always; the rest by weight (a pair is two people)."""
    count = rng.randint(*s.count)
    roles, people = ["stander", "runner", "pair"], 4
    names, weights = zip(*s.role_weights)
    while people < count:
        role = rng.choices(names, weights)[0]
        if role == "pair" and people + 2 > count:
            role = "crosser"
        roles.append(role)
        people += 2 if role == "pair" else 1
    return roles


def _crosser(rng: random.Random, layout: Layout, s: PeopleSettings, start: tuple[Point, int],
             runner: bool = False) -> dict:
    """Door to door and back a few times; a runner once more, and never for the whole episode."""
    other = _other_door(rng, layout, start)
    route = [other if k % 2 == 0 else start[0] for k in range(rng.randint(*s.crossings) + int(runner))]
    after = "loop" if not runner and rng.random() < s.loop_probability else "stop"
    return {"start": start[0], "goals": route, "speed_mps": _u(rng, s.run_mps if runner else s.walk_mps),
            "after_last_goal": after}


def _stander(rng: random.Random, layout: Layout, s: PeopleSettings, start: tuple[Point, int],
             goal_pads: list[Point]) -> dict:
    """Walks in from a door, stands somewhere (a while, or for good where others can still pass)."""
    place = rng.choice(["pad", *sorted(layout.stand)])
    spot = _near_pad(rng, layout, goal_pads) if place == "pad" else rng.choice(
        [p for p in layout.stand[place] if p != start[0]] or list(layout.stand[place]))
    if spot is None:
        place, spot = "door", _other_door(rng, layout, start)
    person = {"start": start[0], "speed_mps": _u(rng, s.walk_mps), "place": place}
    if place in layout.for_good and rng.random() < s.for_good_probability:
        return person | {"goals": [spot], "after_last_goal": "stop"}
    return person | {"goals": [spot, _other_door(rng, layout, start)], "wait_s": [_u(rng, s.stand_s, 1), 0.0],
                     "after_last_goal": "stop"}


def _beside(layout: Layout, p: Point, gap_m: float = 0.6) -> Point:
    """Where a companion starts: next to ``p`` along its wall, else toward the room."""
    along_x = _side(p, layout.size) >= 2
    for sign in (1, -1):
        q = (round(p[0] + sign * gap_m, 2), p[1]) if along_x else (p[0], round(p[1] + sign * gap_m, 2))
        if _free(q, layout.obstacles, layout.size, 0.3):
            return q
    cx, cy = layout.size[0] / 2, layout.size[1] / 2
    norm = max(_dist(p, (cx, cy)), 1e-6)
    return (round(p[0] + (cx - p[0]) / norm * gap_m, 2), round(p[1] + (cy - p[1]) / norm * gap_m, 2))


def _people(rng: random.Random, layout: Layout, s: PeopleSettings, goal_pads: list[Point]) -> list[dict]:
    """The fleet file's ``humans`` (with a ``role`` key, dropped before validation)."""
    people: list[dict] = []
    outer = [d for d in layout.doors if d[1] >= 0]
    for role in _roles(rng, s):
        # Nobody starts on someone else's spot: a free door, else next to a door.
        free = [d for d in outer if all(p["start"] != d[0] for p in people)]
        start = rng.choice(free) if free else (lambda d: (_beside(layout, d[0], 1.2), d[1]))(rng.choice(outer))
        if role == "stander":
            person = _stander(rng, layout, s, start, goal_pads)
        elif role == "runner":
            person = _crosser(rng, layout, s, start, runner=True)
        else:
            person = (_stander(rng, layout, s, start, goal_pads) if role == "pair" and rng.random() < 0.5
                      else _crosser(rng, layout, s, start))
        person = {"id": f"h{len(people) + 1}", "role": role, **person}
        people.append(person)
        if role == "pair":  # the companion: the leader's route and pace, from beside the leader
            mate = {k: v for k, v in person.items() if k not in ("id", "start")}
            people.append({"id": f"h{len(people) + 1}", "start": _beside(layout, person["start"]),
                           **mate, "companion": person["id"]})
    return people


def _fleet_data(layout: Layout, routes: list[tuple[Point, Point]], people: list[dict], s: SceneSettings,
                timeout_s: float) -> dict:
    z = layout.height_m
    return {
        "name": "lab",
        "arena": {"min": [0.0, 0.0, 0.0], "max": [layout.size[0], layout.size[1], z]},
        "obstacles": [{"name": name, "min": [lo[0], lo[1], 0.0], "max": [hi[0], hi[1], z]}
                      for name, lo, hi in layout.obstacles],
        "robot_types": {"crazyflie": dict(ROBOT_TYPE)},
        "robots": [{"id": f"cf{k + 1}", "priority": k, "uri": f"udp://127.0.0.1:{19850 + k}",
                    "start": [a[0], a[1], 0.0], "goal": [b[0], b[1], 0.0]} for k, (a, b) in enumerate(routes)],
        "humans": [{k: v for k, v in p.items() if k not in ("role", "place")} for p in people],
        "safety": {"p_th": s.p_th},
        "prediction": {"grid_resolution_m": 0.25, "horizon_s": 2.0, "goals": [list(d) for d, _ in layout.doors]},
        "planner": {"resolution_m": s.planner_resolution_m, "flight_height_m": 1.0},
        "timing": {"mission_timeout_s": timeout_s},
        "zenoh": dict(ZENOH),
    }


def _draw(rng: random.Random, kind: str) -> Fleet | None:
    """One attempt at a scene of ``kind``: None if this draw breaks a rule."""
    from scaffold_agents.eval.scenario import straight_line_time_s

    make, settings = KINDS[kind]
    s: SceneSettings = settings.scene
    layout = make(rng, settings)
    pads = _pads(layout, s)
    routes = _routes(rng, layout, pads, rng.randint(*s.robots), s)
    if routes is None:
        return None
    people = _people(rng, layout, s.people, [b for _, b in routes])
    data = _fleet_data(layout, routes, people, s, s.timeout_min_s)
    try:
        fleet = Fleet.model_validate(data)
    except ValidationError:
        return None
    timeout = max(s.timeout_min_s, round(s.timeout_factor * straight_line_time_s(fleet) + s.timeout_extra_s))
    return Fleet.model_validate(data | {"timing": {"mission_timeout_s": float(timeout)}})


def generate(kind: str, seed: int) -> Fleet:
    """Scene ``seed`` of ``kind``: the same fleet for the same seed, on any machine."""
    if kind not in KINDS:
        raise ValueError(f"unknown scene kind {kind!r} (kinds: {', '.join(KINDS)})")
    rng = random.Random(seed)
    for _ in range(MAX_DRAWS):
        fleet = _draw(rng, kind)
        if fleet is not None:
            return fleet
    raise RuntimeError(f"no valid {kind} scene in {MAX_DRAWS} draws from seed {seed}")


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def _toml_table(name: str, table: dict, out: list[str]) -> None:
    """``table`` as TOML under ``name``: plain keys first, then sub-tables and arrays of tables."""
    plain = {k: v for k, v in table.items() if v is not None and not isinstance(v, dict)
             and not (isinstance(v, list) and v and isinstance(v[0], dict))}
    if name and (plain or not table):
        out.append(f"\n[{name}]")
    out.extend(f"{k} = {_toml_value(v)}" for k, v in plain.items())
    for key, value in table.items():
        path = f"{name}.{key}" if name else key
        if isinstance(value, dict):
            _toml_table(path, value, out)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for item in value:
                out.append(f"\n[[{path}]]")
                out.extend(f"{k} = {_toml_value(v)}" for k, v in item.items() if v is not None)


def fleet_toml(fleet: Fleet, header: str = "") -> str:
    """The fleet as a fleet file (settings at their defaults left out): ``parse_fleet`` reads it back."""
    data = fleet.model_dump(mode="json", exclude_defaults=True)
    out = [f"# {line}" if line else "#" for line in header.splitlines()]
    _toml_table("", data, out)
    return "\n".join(out).lstrip("\n") + "\n"
