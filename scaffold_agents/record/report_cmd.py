"""``scaffold report RUN_DIR``: turn a run's flight log into metrics.json and figures."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from scaffold_agents.errors import UserError
from scaffold_agents.record.report import METRICS_NAME, write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Read RUN_DIR/log.mcap and RUN_DIR/fleet.toml; write RUN_DIR/metrics.json (collisions by kind, "
        "minimum separations, robots at goal, mission time, TEB violations, planning and prediction "
        "latency, replanning rate, message ages) and PNG figures (paths with TEB boxes and human paths, "
        "a prediction snapshot, separations and beta over time), and replay.gif, the top view animated. "
        "Definitions: docs/metrics.md."
    )
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder written by scaffold launch or scaffold record")
    parser.add_argument("--json", action="store_true", help="print metrics.json as one line on the last stdout line")
    parser.add_argument("--no-figures", action="store_true", help="write metrics.json only")


def summary_lines(metrics: dict) -> list[str]:
    c = metrics["collisions"]
    def fmt(v, unit=""):
        return "n/a" if v is None else f"{v:g}{unit}"
    return [
        f"robots at goal: {metrics['robots_at_goal']}/{metrics['robots']}",
        f"collisions: robot-robot {fmt(c['robot_robot'])}, robot-human {fmt(c['robot_human'])}, "
        f"robot-static {fmt(c['robot_static'])}",
        f"min separation: robot-robot {fmt(metrics['min_sep_robot_robot_m'], ' m')}, "
        f"robot-human {fmt(metrics['min_sep_robot_human_m'], ' m')}",
        f"TEB violations: {fmt(metrics['teb_violations'])}",
        f"mission time: {fmt(metrics['mission_time_s'], ' s')}",
        f"planning: p50 {fmt(metrics['plan_ms_p50'], ' ms')}, p99 {fmt(metrics['plan_ms_p99'], ' ms')}; "
        f"prediction: p50 {fmt(metrics['predict_ms_p50'], ' ms')}, p99 {fmt(metrics['predict_ms_p99'], ' ms')}",
        f"slowest replanning: {fmt(metrics['replan_hz_min'], ' Hz')}; message age p99 "
        f"{fmt(metrics['message_age_ms_p99'], ' ms')}",
        *[f"note: {note}" for note in metrics.get("notes", [])],
    ]


def run(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir} is not a folder")
    metrics = write_report(run_dir, figures=not args.no_figures)
    for line in summary_lines(metrics):
        print(line, file=sys.stderr)
    shown = [*metrics.get("figures", []), *([metrics["replay"]] if metrics.get("replay") else [])]
    figures = f" and {', '.join(shown)}" if shown else ""
    print(f"wrote {run_dir / METRICS_NAME}" + figures, file=sys.stderr)
    if args.json:
        print(json.dumps(metrics, separators=(",", ":")), flush=True)
    return 0
