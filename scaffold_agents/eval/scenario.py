"""Seeded episodes of a fleet file: the same robots and room, new walkers, wind and noise.

A fleet file (``deploy/eval_swap.toml`` for the delay study) fixes the room,
the robots and the predictor's candidate goals. Episode ``seed`` keeps all of
that and draws:

- the humans: each crosses the room ``CROSSINGS`` times between two of the
  predictor's candidate goals (doors) on different walls, at a speed drawn
  from ``HUMAN_SPEED_MPS``, and then stays at the door it ended at. Three
  crossings of a 10 m room take about as long as the robots' swap, so robots
  must deal with people and with each other in the same space for the whole
  mission;
- ``sim.seed``: wind gusts, mocap noise and the crowd's own noise;
- (in the harness) the network's jitter and loss draws and the phases of
  every robot's loops.

With ``humans="file"`` the fleet file's own humans are kept (the real-process
agreement test flies exactly the file).
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from scaffold_agents.runtime.config import Fleet, Human

HUMAN_SPEED_MPS = (0.9, 1.3)
CROSSINGS = 3


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: the fleet it flies and the seed of everything random in it."""

    fleet: Fleet
    seed: int


def _side(point: tuple[float, float], lo: tuple[float, float], hi: tuple[float, float]) -> int:
    """Which wall a boundary point is nearest: 0 west, 1 east, 2 south, 3 north."""
    x, y = point
    distances = [x - lo[0], hi[0] - x, y - lo[1], hi[1] - y]
    return int(min(range(4), key=lambda k: distances[k]))


def random_walkers(fleet: Fleet, seed: int, count: int | None = None) -> list[Human]:
    """``count`` humans (default: as many as the file has) crossing between candidate goals on different walls."""
    rng = random.Random(seed)
    goals = [(float(g[0]), float(g[1])) for g in fleet.candidate_goals()]
    lo, hi = (fleet.arena.min[0], fleet.arena.min[1]), (fleet.arena.max[0], fleet.arena.max[1])
    count = len(fleet.humans) if count is None else count
    radius = fleet.humans[0].radius_m if fleet.humans else 0.25
    humans = []
    for k in range(count):
        start = rng.choice(goals)
        others = [g for g in goals if _side(g, lo, hi) != _side(start, lo, hi)] or [g for g in goals if g != start]
        goal = rng.choice(others)
        speed = round(rng.uniform(*HUMAN_SPEED_MPS), 3)
        route = [goal if i % 2 == 0 else start for i in range(CROSSINGS)]
        humans.append(Human(id=f"h{k + 1}", start=start, goals=route, speed_mps=speed, radius_m=radius))
    return humans


def episode(fleet: Fleet, seed: int, humans: str = "random") -> EpisodeSpec:
    """The fleet for episode ``seed``: random walkers (``humans="random"``) or the file's own (``"file"``)."""
    update: dict = {"sim": fleet.sim.model_copy(update={"seed": int(seed)})}
    if humans == "random":
        update["humans"] = random_walkers(fleet, seed)
    elif humans != "file":
        raise ValueError(f"humans must be 'random' or 'file', not {humans!r}")
    varied = fleet.model_copy(update=update)
    # Re-validate: the walkers' points must be free in this room, as a fleet file's would.
    return EpisodeSpec(Fleet.model_validate(varied.model_dump()), int(seed))


def straight_line_time_s(fleet: Fleet) -> float:
    """The longest robot's unobstructed flight at its planning speed (climb, cruise, descent)."""
    worst = 0.0
    for robot in fleet.robots:
        v = fleet.robot_type(robot.id).planner_speed_mps
        (x0, y0, _), (x1, y1, _) = robot.start, robot.goal
        # Per-axis speed bound: a diagonal runs at v on both axes.
        cruise = max(abs(x1 - x0), abs(y1 - y0)) / v
        worst = max(worst, cruise + 2.0 * fleet.planner.flight_height_m / v)
    return worst
