"""The crowd's own cost: ``python -m scaffold_agents.sim.crowd_bench [--fleet F] [--humans 10,50] [--json]``.

``scaffold bench sim`` measures the whole lab process (drones, firmware,
mocap, Zenoh) with the fleet's humans; this isolates :meth:`Crowd.step`. In
the fleet's room, with its drones at their start positions (every other one
lifted to 1 m, so both parked and hovering drones push), ``--humans`` people
walk back and forth between random candidate goals of the fleet, with waits,
a runner in ten and pairs. Reported per crowd size: the process CPU time of
building the crowd (the navigation fields; once per room and goal in a
process) and of one step at the lab's 50 Hz (best of ``--repeats`` runs of
``--steps`` steps, after a warm-up), and that as a share of one core.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

import numpy as np

from scaffold_agents.sim.humans import Crowd, SimHuman

HUMAN_DT_S = 0.02


def walkers(fleet, count: int, seed: int) -> list[SimHuman]:
    """``count`` people between the fleet's candidate goals: mostly walkers, some waiting, runners, pairs."""
    rng = random.Random(seed)
    goals = [(float(g[0]), float(g[1])) for g in fleet.candidate_goals()]
    people: list[SimHuman] = []
    for k in range(count):
        start, first, second = rng.sample(goals, 3)
        if k % 10 == 9 and people and people[-1].companion is None:
            lead = people[-1]
            people.append(SimHuman(f"h{k}", (lead.start[0] + 0.3, lead.start[1] + 0.3), (), companion=lead.id))
            continue
        speed = 2.5 if k % 10 == 4 else round(rng.uniform(0.9, 1.4), 2)
        wait = (round(rng.uniform(0.0, 5.0), 1), 0.0) if k % 3 == 0 else ()
        people.append(SimHuman(f"h{k}", start, (first, second), speed, after_last_goal="loop", wait_s=wait))
    return people


def measure(fleet, count: int, steps: int, repeats: int, seed: int) -> dict:
    arena = ((fleet.arena.min[0], fleet.arena.min[1]), (fleet.arena.max[0], fleet.arena.max[1]))
    obstacles = [((o.min[0], o.min[1]), (o.max[0], o.max[1])) for o in fleet.obstacles]
    robots = np.array([r.start for r in fleet.robots], dtype=float).reshape(-1, 3)
    robots[::2, 2] = fleet.arena.min[2] + 1.0
    cpu = time.process_time()
    crowd = Crowd(walkers(fleet, count, seed), arena, obstacles, seed, floor_z=fleet.arena.min[2])
    build = time.process_time() - cpu
    for _ in range(steps // 4):
        crowd.step(HUMAN_DT_S, robots)
    best = np.inf
    for _ in range(repeats):
        cpu = time.process_time()
        for _ in range(steps):
            crowd.step(HUMAN_DT_S, robots)
        best = min(best, (time.process_time() - cpu) / steps)
    return {"humans": count, "build_ms": round(1e3 * build, 1), "step_us": round(1e6 * best),
            "percent_of_one_core_at_50hz": round(100 * best / HUMAN_DT_S, 2)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", default=str(Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"))
    parser.add_argument("--humans", default="10,50", help="crowd sizes, comma separated")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)


def run(args: argparse.Namespace) -> dict:
    """Bench module API (``add_arguments``, ``run -> dict``), so that ``scaffold bench`` can expose it."""
    from scaffold_agents.runtime.config import load_fleet

    fleet = load_fleet(args.fleet)
    rows = [measure(fleet, int(n), args.steps, args.repeats, args.seed) for n in args.humans.split(",")]
    return {"fleet": Path(args.fleet).name, "robots": len(fleet.robots), "crowds": rows}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m scaffold_agents.sim.crowd_bench",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    add_arguments(parser)
    args = parser.parse_args(argv)
    result = run(args)
    if args.json:
        print(json.dumps(result, separators=(",", ":")))
    else:
        for row in result["crowds"]:
            print("  ".join(f"{k}={v}" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
