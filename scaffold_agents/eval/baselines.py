"""Our system against what a user would otherwise pick, on the delay study's episodes.

    python -m scaffold_agents.eval.baselines --json [--runs N] [--delays 0,200] [--variants ...]

Every variant of :mod:`scaffold_agents.eval.variants` (ours, ORCA, our planner
with a constant-velocity human predictor, with fixed beta, with independent
planning) flies the same seeded episodes of the same fleet file (default
``deploy/eval_swap.toml``) through the same harness, scored by the same
metrics: success rate (every robot at its goal, no contact of any kind,
mission ended), collision rate (episodes with a contact), time to goal, path
length, minimum separations. Last stdout line with ``--json``: one object,
``rows`` keyed by variant then delay.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from scaffold_agents.errors import UserError

DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "deploy" / "eval_swap.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from scaffold_agents.eval.variants import VARIANTS

    parser.add_argument("--runs", type=int, default=20, help="seeded episodes per variant and delay (default 20)")
    parser.add_argument("--delays", default="0", help="one-way delays in ms, comma separated (default 0)")
    parser.add_argument("--scope", choices=("peers", "links"), default="peers",
                        help="what the delay acts on (see bench delay)")
    parser.add_argument("--variants", default=",".join(v for v in VARIANTS if v != "no_inflation"),
                        help="comma separated (default: every variant but the delay ablation)")
    parser.add_argument("--fleet", default=str(DEFAULT_FLEET))
    parser.add_argument("--seed", type=int, default=0, help="first episode seed (default 0)")
    parser.add_argument("--rows", default=None, metavar="FILE",
                        help="append every episode's summary to FILE (JSON lines) and skip episodes already in it")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--json", action="store_true", help="one JSON object on the last stdout line")


def run(args: argparse.Namespace) -> dict:
    from scaffold_agents.eval.episode import EpisodeOptions
    from scaffold_agents.eval.runner import aggregate, job, run_many, stderr_progress
    from scaffold_agents.eval.variants import VARIANTS
    from scaffold_agents.runtime.config import load_fleet

    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or not variants:
        raise UserError(f"--variants: unknown {unknown} (choose from {', '.join(VARIANTS)})")
    try:
        delays = [float(d) for d in args.delays.split(",") if d.strip()]
    except ValueError:
        raise UserError("--delays must be numbers in ms separated by commas") from None
    if args.runs < 1:
        raise UserError("--runs must be at least 1")
    fleet = load_fleet(args.fleet)
    jobs = []
    # Seed by seed, so that a run stopped early (and resumed from --rows) has every cell equally filled.
    for k in range(args.runs):
        for variant in variants:
            for delay in delays:
                options = EpisodeOptions(variant=variant, delay_s=delay / 1e3, jitter_s=delay / 4e3,
                                         delay_scope=args.scope)
                jobs.append(job(fleet, args.seed + k, options, tag=f"{variant}@{delay:g}ms"))
    started = time.monotonic()
    rows = run_many(jobs, workers=args.workers, progress=stderr_progress("baselines"),
                    rows_file=Path(args.rows) if args.rows else None)
    table = {v: {f"{d:g}": aggregate([r for r in rows if r["tag"] == f"{v}@{d:g}ms"]) for d in delays}
             for v in variants}
    return {"fleet": Path(args.fleet).name, "runs": args.runs, "delays_ms": delays, "scope": args.scope,
            "variants": variants, "rows": table, "wall_time_s": round(time.monotonic() - started, 1),
            "episodes": len(rows)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m scaffold_agents.eval.baselines",
                                     description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        result = run(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, separators=(",", ":")))
    else:
        for variant, per_delay in result["rows"].items():
            for delay, row in per_delay.items():
                print(f"{variant:>18} @ {delay:>4} ms: success {row['success_pct']}%, collision-free "
                      f"{row['collision_free_pct']}%, time to goal {row['time_to_goal_s']} s, "
                      f"path {row['path_length_m']} m, min sep robot {row['min_sep_robot_robot_m']} m, "
                      f"human {row['min_sep_robot_human_m']} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
