"""``scaffold bench scenes``: the robots through a family of generated rooms, at several delays.

Each run ``k`` draws one scene of every kind (``scaffold_agents/eval/scenes.py``:
``open``, ``two_rooms``, ``corridor``, ``plaza``) from seed ``--seed + k`` and flies
it in the fast-time harness at every ``--delays`` value, as ``scaffold bench
delay`` does (RMADER's scope: only robot-to-robot plans are late, jitter a
quarter of the delay), people as the scene file has them. Per kind and per
delay: collision-free and success percentages (success: every robot at its goal
or landed near it, no contact), landings near the goal, timeouts by cause,
stuck time (p99 over episodes) and time to goal over the first delay's.
``--write-fleet KIND SEED FILE`` writes one scene as a fleet file instead.

Last stdout line (``--json``): ``kinds`` {kind: {episodes, collision_free_pct,
success_pct, landed_near_goal_pct, timeouts_by_cause, stuck_s_p99,
time_to_goal_ratio, by_delay: [...]}}, overall ``collision_free_pct``,
``success_pct``, ``stuck_s_p99``, ``delays_ms``, ``runs``, wall time and
episodes per minute.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from scaffold_agents.bench.sweep import (
    JITTER_FRACTION,
    compute_charge,
    compute_label,
    delay_options,
    parse_delays,
    ratio_to_first,
    run_timed,
    sweep_stats,
)
from scaffold_agents.errors import UserError

DEFAULT_DELAYS_MS = (0, 100, 300)
SCOPE = "peers"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from scaffold_agents.eval.scenes import KINDS

    parser.add_argument("--runs", type=int, default=10, help="scenes per kind, each flown at every delay (default 10)")
    parser.add_argument("--delays", default=",".join(str(d) for d in DEFAULT_DELAYS_MS),
                        help="one-way delays of robot-to-robot plans in ms, comma separated (default 0,100,300)")
    parser.add_argument("--kinds", default=",".join(KINDS),
                        help=f"scene kinds, comma separated (default all: {','.join(KINDS)})")
    parser.add_argument("--seed", type=int, default=0, help="first scene seed (default 0)")
    parser.add_argument("--rows", default=None, metavar="FILE",
                        help="append every episode's summary to FILE (JSON lines) and skip episodes already in it")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    parser.add_argument("--compute-ms", type=float, default=None,
                        help="charge this much per planning cycle instead of its measured CPU time")
    parser.add_argument("--write-fleet", nargs=3, metavar=("KIND", "SEED", "FILE"), default=None,
                        help="write scene SEED of KIND as a fleet file to FILE (to fly with scaffold launch) and stop")


def _kinds(text: str) -> list[str]:
    from scaffold_agents.eval.scenes import KINDS

    kinds = [k.strip() for k in text.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in KINDS]
    if not kinds or unknown:
        raise UserError(f"--kinds must name scene kinds from {', '.join(KINDS)}"
                        + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
    return list(dict.fromkeys(kinds))


def write_fleet(kind: str, seed_text: str, path: str) -> dict:
    """``--write-fleet``: one generated scene as a fleet file."""
    from scaffold_agents.eval.scenes import fleet_toml, generate

    _kinds(kind)
    try:
        seed = int(seed_text)
    except ValueError:
        raise UserError(f"--write-fleet: SEED must be an integer, not {seed_text!r}") from None
    fleet = generate(kind, seed)
    header = (f"A generated {kind} scene, seed {seed} (scaffold_agents/eval/scenes.py).\n"
              f"Written by: scaffold bench scenes --write-fleet {kind} {seed} {Path(path).name}")
    try:
        Path(path).write_text(fleet_toml(fleet, header), encoding="utf-8")
    except OSError as exc:
        raise UserError(f"--write-fleet: cannot write {path}: {exc}") from None
    return {"kind": kind, "seed": seed, "file": str(path), "arena_max": list(fleet.arena.max),
            "robots": len(fleet.robots), "humans": len(fleet.humans), "obstacles": len(fleet.obstacles),
            "mission_timeout_s": fleet.timing.mission_timeout_s}


def _check(args: argparse.Namespace) -> tuple[list[str], list[float]]:
    if args.runs < 1:
        raise UserError("--runs must be at least 1")
    if args.workers is not None and args.workers < 1:
        raise UserError("--workers must be at least 1")
    return _kinds(args.kinds), parse_delays(args.delays)


def _failures(rows: list[dict]) -> list[dict]:
    """The episodes that did not succeed: where to look first."""
    return [{"tag": r["tag"], "seed": r["seed"], "outcome": r["outcome"], "collisions": r["collisions"],
             "robots_home": r["robots_home"], "robots": r["robots"], "timeout_causes": r["timeout_causes"],
             "stuck_s": r["stuck_s"]} for r in rows if not r["success_home"]]


def run(args: argparse.Namespace) -> dict:
    from scaffold_agents.eval.runner import aggregate_outcomes, job
    from scaffold_agents.eval.scenes import generate

    if args.write_fleet:
        return write_fleet(*args.write_fleet)
    kinds, delays = _check(args)
    compute = compute_charge(args.compute_ms)
    jobs = []
    for k in range(args.runs):  # seed by seed, so a sweep stopped early has every cell equally filled
        for kind in kinds:
            fleet = generate(kind, args.seed + k)
            for delay in delays:
                jobs.append(job(fleet, args.seed + k, delay_options(delay, compute, SCOPE), humans="file",
                                tag=f"{kind}@{delay:g}ms"))
    print(f"bench scenes: {len(jobs)} episodes, kinds {kinds}, delays {delays} ms, {args.runs} scenes per kind",
          file=sys.stderr, flush=True)
    rows, wall = run_timed(jobs, "scenes", args.workers, args.rows)
    table = {}
    for kind in kinds:
        by_delay = [{"delay_ms": d, **aggregate_outcomes([r for r in rows if r["tag"] == f"{kind}@{d:g}ms"])}
                    for d in delays]
        table[kind] = {**aggregate_outcomes([r for r in rows if r["tag"].startswith(f"{kind}@")]),
                       "time_to_goal_ratio": ratio_to_first([d["time_to_goal_s"] for d in by_delay]),
                       "by_delay": by_delay}
    overall = aggregate_outcomes(rows)
    return {
        "kinds_run": kinds, "delays_ms": delays, "jitter_ms": [d * JITTER_FRACTION for d in delays],
        "scope": SCOPE, "runs": args.runs, "first_seed": args.seed, "compute_charge": compute_label(args.compute_ms),
        "collision_free_pct": overall["collision_free_pct"], "success_pct": overall["success_pct"],
        "stuck_s_p99": overall["stuck_s_p99"], "landed_near_goal_pct": overall["landed_near_goal_pct"],
        "timeouts_by_cause": overall["timeouts_by_cause"],
        "kinds": table, "failures": _failures(rows),
        **sweep_stats(rows, wall, args.workers, len(jobs)),
    }
