"""``scaffold bench NAME``: each benchmark is a module ``scaffold_agents.bench.<name>``.

A benchmark module exposes ``add_arguments(parser)`` and ``run(args) -> dict``.
Progress goes to stderr; stdout gets a human summary, or with ``--json`` the
result as one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from scaffold_agents.errors import UserError

BENCHMARKS: dict[str, str] = {
    "messaging": "Pose stream at 100 Hz between two OS processes over Zenoh: one-way latency",
    "teb": "FaSTrack: tracking error bound vs analytic bound, compute time, closed-loop Monte Carlo",
    "prediction": "human prediction: update+predict time per human, calibration on simulated and real pedestrians",
    "planning": "planner: plan time per robot on a snapshot of the paper's scenario",
    "scale": "per-robot cycle time as humans and robots grow",
    "delay": "delay sweep: collision-free rate vs one-way delay, with and without age-aware inflation",
    "scenes": "generated rooms (open, two rooms, corridor, plaza) at several delays: success, stuck time, "
              "timeout causes",
    "mocap": "mocap bridge: pose age and rate from the mock backend through zenoh",
    "record": "flight recorder: messages per second recorded, drops and CPU",
    "sim": "simulated lab: CPU use with the paper's fleet under a cflib load generator",
    "crowd": "simulated crowd: CPU per step and to build, with waits, runners and pairs",
    "faults": "fault campaign against real processes: kills, freezes, router restart, mocap and link faults, "
              "garbage, e-stop; contacts, peer-loss detection and motor cut-off times",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(BENCHMARKS), help="; ".join(f"{k}: {v}" for k, v in BENCHMARKS.items()))
    parser.add_argument("rest", nargs=argparse.REMAINDER,
                        help="the benchmark's own options (see scaffold bench NAME --help)")


def run(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(f"scaffold_agents.bench.{args.name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"scaffold_agents.bench.{args.name}":
            raise UserError(f"benchmark {args.name!r} is not built yet") from None
        raise
    parser = argparse.ArgumentParser(prog=f"scaffold bench {args.name}", description=BENCHMARKS[args.name])
    parser.add_argument("--json", action="store_true",
                        help="print the result as one JSON object on the last stdout line")
    module.add_arguments(parser)
    bench_args = parser.parse_args(args.rest)
    result = module.run(bench_args)
    if bench_args.json:
        print(json.dumps(result, separators=(",", ":")))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    sys.stdout.flush()
    return 0
