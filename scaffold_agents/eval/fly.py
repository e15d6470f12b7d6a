"""One fast-time episode of a fleet file: ``scaffold launch``'s mission without the real processes.

    python -m scaffold_agents.eval.fly --fleet deploy/paper.toml --json
    python -m scaffold_agents.eval.fly --fleet deploy/eval_swap.toml --seed 3 --humans random --delay 200

Prints the run's metrics (the same object ``scaffold launch --json`` prints,
from the same :func:`scaffold_agents.record.report.compute_metrics`) as one
JSON line, with the harness's own numbers (simulated and CPU time) added
under ``harness``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

from scaffold_agents.errors import UserError


def main(argv: list[str] | None = None) -> int:
    from scaffold_agents.eval.episode import EpisodeOptions, run_episode
    from scaffold_agents.eval.scenario import episode
    from scaffold_agents.eval.variants import VARIANTS
    from scaffold_agents.runtime.config import load_fleet

    parser = argparse.ArgumentParser(prog="python -m scaffold_agents.eval.fly", description=__doc__.splitlines()[0])
    parser.add_argument("--fleet", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--humans", choices=("file", "random"), default="file",
                        help="the fleet file's humans (default) or new walkers drawn from the seed")
    parser.add_argument("--variant", choices=VARIANTS, default="scaffold")
    parser.add_argument("--delay", type=float, default=0.0, help="one-way delay in ms")
    parser.add_argument("--jitter", type=float, default=None, help="jitter in ms (default a quarter of the delay)")
    parser.add_argument("--scope", choices=("links", "peers"), default="links",
                        help="links (default, as scaffold launch --delay) or peers (only robot-to-robot plans)")
    parser.add_argument("--timeout", type=float, default=None,
                        help="simulated seconds (default the fleet's mission timeout)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    try:
        fleet = load_fleet(args.fleet)
        spec = episode(fleet, args.seed, humans=args.humans)
        jitter = args.delay / 4 if args.jitter is None else args.jitter
        if not 0 <= jitter <= args.delay:
            raise UserError("--jitter must be between 0 and --delay")
        options = EpisodeOptions(variant=args.variant, delay_s=args.delay / 1e3, jitter_s=jitter / 1e3,
                                 delay_scope=args.scope, max_time_s=args.timeout)
        cpu = time.process_time()
        result = run_episode(spec.fleet, spec.seed, options)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    metrics = dict(result.metrics)
    metrics["harness"] = {"sim_time_s": round(result.sim_time_s, 3), "wall_time_s": round(result.wall_time_s, 3),
                          "cpu_time_s": round(time.process_time() - cpu, 3), "cpu_by_part_s": result.cpu_by_part_s,
                          "path_length_m": {k: round(v, 3) for k, v in result.path_length_m.items()},
                          "seed": args.seed, "variant": args.variant}
    if args.json:
        print(json.dumps(metrics, separators=(",", ":")))
    else:
        print(json.dumps(result.summary(), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
