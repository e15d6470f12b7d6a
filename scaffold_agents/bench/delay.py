"""``scaffold bench delay``: RMADER's delay study, for our system, in the fast-time harness.

Added one-way delay on what robots tell each other (``--scope peers``, the
default and RMADER's protocol: a plan is late by the delay, sensing is on time)
or on every robot's link (``--scope links``, the launcher's topology: mocap
crosses one delayed link, a peer's plan two), with jitter of a quarter of the
delay (order kept), for ``--runs`` seeded episodes per delay of a scenario
where robots must interact (default ``deploy/eval_swap.toml``: four robots
swapping across a room with walkers, new walkers per seed). The same episodes
again with the age-aware inflation switched off (``no_inflation``: peers'
plans taken as fresh, the own TEB not grown for the pose age).

Per delay: collision-free percentage, collisions by kind, minimum
separations, mean time to goal, success and timeouts, message ages; the wall
time of the sweep and episodes per minute. Last stdout line (``--json``): one
object with at least ``delays_ms``, ``runs``, ``collision_free_pct``,
``collision_free_pct_no_inflation``, ``time_to_goal_s`` (lists aligned with
``delays_ms``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from scaffold_agents.bench.sweep import (
    compute_charge,
    compute_label,
    delay_options,
    parse_delays,
    ratio_to_first,
    run_timed,
    sweep_stats,
)
from scaffold_agents.errors import UserError

DEFAULT_DELAYS_MS = (0, 50, 100, 200, 300)
DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "deploy" / "eval_swap.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=100, help="seeded episodes per delay and variant (default 100)")
    parser.add_argument("--delays", default=",".join(str(d) for d in DEFAULT_DELAYS_MS),
                        help="one-way delays per link in ms, comma separated (default 0,50,100,200,300)")
    parser.add_argument("--jitter-fraction", type=float, default=0.25,
                        help="jitter as a fraction of the delay, uniform +- (default 0.25)")
    parser.add_argument("--scope", choices=("peers", "links"), default="peers",
                        help="peers (default): RMADER's protocol, only robot-to-robot plans are late, once end to "
                             "end, sensing on time; links: the launcher's topology, every message to and from a "
                             "robot crosses its delayed link (mocap one hop, plans two)")
    parser.add_argument("--loss", type=float, default=0.0, help="message loss probability per hop (default 0)")
    parser.add_argument("--fleet", default=str(DEFAULT_FLEET),
                        help="scenario fleet file (default deploy/eval_swap.toml)")
    parser.add_argument("--seed", type=int, default=0, help="first episode seed (default 0)")
    parser.add_argument("--rows", default=None, metavar="FILE",
                        help="append every episode's summary to FILE (JSON lines) and skip episodes already in it")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    parser.add_argument("--compute-ms", type=float, default=None,
                        help="charge this much per planning cycle instead of its measured CPU time")
    parser.add_argument("--no-ablation", action="store_true", help="skip the runs with the inflation switched off")
    parser.add_argument("--variant", default="scaffold", help="decision logic of the main runs (default scaffold)")


def run(args: argparse.Namespace) -> dict:
    from scaffold_agents.eval.runner import aggregate, job
    from scaffold_agents.eval.variants import VARIANTS
    from scaffold_agents.runtime.config import load_fleet

    if args.runs < 1:
        raise UserError("--runs must be at least 1")
    if not 0 <= args.jitter_fraction <= 1:
        raise UserError("--jitter-fraction must be in [0, 1] (jitter cannot exceed the delay)")
    if not 0 <= args.loss < 1:
        raise UserError("--loss must be a probability in [0, 1)")
    if args.variant not in VARIANTS:
        raise UserError(f"--variant must be one of {', '.join(VARIANTS)}")
    delays = parse_delays(args.delays)
    fleet = load_fleet(args.fleet)
    compute = compute_charge(args.compute_ms)
    variants = [args.variant] + ([] if args.no_ablation else ["no_inflation"])
    jobs = []
    # Seed by seed, so that a sweep stopped early (and resumed from --rows) has every cell equally filled.
    for k in range(args.runs):
        for variant in variants:
            for delay in delays:
                options = delay_options(delay, compute, args.scope, variant, args.jitter_fraction, args.loss)
                jobs.append(job(fleet, args.seed + k, options, tag=f"{variant}@{delay:g}ms"))
    print(f"bench delay: {len(jobs)} episodes of {Path(args.fleet).name} ({len(fleet.robots)} robots, "
          f"{len(fleet.humans)} humans), delays {delays} ms, variants {variants}", file=sys.stderr, flush=True)
    rows, wall = run_timed(jobs, "delay", args.workers, args.rows)
    table: dict[str, list[dict]] = {}
    for variant in variants:
        table[variant] = []
        for delay in delays:
            tag = f"{variant}@{delay:g}ms"
            table[variant].append({"delay_ms": delay, **aggregate([r for r in rows if r["tag"] == tag])})
    main = table[args.variant]
    ablated = table.get("no_inflation", [])

    def column(rows_: list[dict], key: str) -> list:
        return [r[key] for r in rows_]

    result = {
        "fleet": Path(args.fleet).name,
        "robots": len(fleet.robots),
        "humans": len(fleet.humans),
        "variant": args.variant,
        "delays_ms": delays,
        "jitter_ms": [d * args.jitter_fraction for d in delays],
        "loss": args.loss,
        "scope": args.scope,
        "runs": args.runs,
        "first_seed": args.seed,
        "compute_charge": compute_label(args.compute_ms),
        "collision_free_pct": column(main, "collision_free_pct"),
        "collision_free_pct_no_inflation": column(ablated, "collision_free_pct"),
        "success_pct": column(main, "success_pct"),
        "success_pct_no_inflation": column(ablated, "success_pct"),
        "time_to_goal_s": column(main, "time_to_goal_s"),
        "time_to_goal_s_no_inflation": column(ablated, "time_to_goal_s"),
        "time_to_goal_ratio_vs_0ms": ratio_to_first(column(main, "time_to_goal_s")),
        "collisions_by_kind": column(main, "episodes_with_collision_by_kind"),
        "collisions_by_kind_no_inflation": column(ablated, "episodes_with_collision_by_kind"),
        "min_sep_robot_robot_m": column(main, "min_sep_robot_robot_m"),
        "min_sep_robot_robot_m_no_inflation": column(ablated, "min_sep_robot_robot_m"),
        "min_sep_robot_human_m": column(main, "min_sep_robot_human_m"),
        "min_sep_robot_human_m_no_inflation": column(ablated, "min_sep_robot_human_m"),
        "reference_conflict_episodes": column(main, "reference_conflict_episodes"),
        "reference_conflict_episodes_no_inflation": column(ablated, "reference_conflict_episodes"),
        "reference_conflicts_measured_on": column(main, "reference_conflicts_measured_on"),
        "reference_min_gap_m": column(main, "reference_min_gap_m"),
        "reference_min_gap_m_no_inflation": column(ablated, "reference_min_gap_m"),
        "teb_violations": column(main, "teb_violations"),
        "teb_violations_no_inflation": column(ablated, "teb_violations"),
        "message_age_ms_p99": column(main, "message_age_ms_p99"),
        "table": table,
        **sweep_stats(rows, wall, args.workers, len(jobs)),
    }
    return result
