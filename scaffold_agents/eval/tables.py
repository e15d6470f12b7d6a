"""Markdown tables for docs/results.md from the benchmarks' JSON (their last stdout line).

    scaffold bench delay --json --runs 10 | tail -1 > delay.json
    python -m scaffold_agents.eval.tables delay delay.json
    python -m scaffold_agents.eval.tables scale scale.json
    python -m scaffold_agents.eval.tables baselines baselines.json
"""

from __future__ import annotations

import json
import sys


def _fmt(value, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _kinds(counts: dict) -> str:
    return "/".join(str(counts[k]) for k in ("robot_robot", "robot_human", "robot_static"))


def delay_table(result: dict) -> str:
    lines = [
        "| one-way delay (ms) | jitter (ms) | plan age p99 (ms) | episodes | collision-free % "
        "| collision-free %, inflation off "
        "| episodes with contact r-r/r-h/r-static | same, inflation off "
        "| episodes with reference-box overlap | same, inflation off | min reference-box gap (m) | same, inflation off "
        "| min sep robot-robot (m) | same, inflation off "
        "| min sep robot-human (m) | success % | timeouts | time to goal (s) | x 0 ms "
        "| time to goal, inflation off (s) |",
        "|" + "---|" * 20,
    ]
    main = result["table"][result["variant"]]
    off = result["table"].get("no_inflation", [{}] * len(main))
    for k, delay in enumerate(result["delays_ms"]):
        row, row_off = main[k], off[k] if off else {}
        lines.append("| " + " | ".join([
            _fmt(delay, 0), _fmt(result["jitter_ms"][k], 0), _fmt(row["message_age_ms_p99"], 0),
            str(row["episodes"]),
            _fmt(row["collision_free_pct"], 0), _fmt(row_off.get("collision_free_pct"), 0),
            _kinds(row["episodes_with_collision_by_kind"]),
            _kinds(row_off["episodes_with_collision_by_kind"]) if row_off else "-",
            f"{row.get('reference_conflict_episodes', '-')} of {row.get('reference_conflicts_measured_on', '-')}",
            f"{row_off.get('reference_conflict_episodes', '-')} of "
            f"{row_off.get('reference_conflicts_measured_on', '-')}",
            _fmt(row.get("reference_min_gap_m"), 3), _fmt(row_off.get("reference_min_gap_m"), 3),
            _fmt(row["min_sep_robot_robot_m"]), _fmt(row_off.get("min_sep_robot_robot_m")),
            _fmt(row["min_sep_robot_human_m"]), _fmt(row["success_pct"], 0), str(row["timeouts"]),
            _fmt(row["time_to_goal_s"], 1), _fmt(result["time_to_goal_ratio_vs_0ms"][k]),
            _fmt(row_off.get("time_to_goal_s"), 1),
        ]) + " |")
    return "\n".join(lines)


def baselines_table(result: dict) -> str:
    lines = [
        "| variant | delay (ms) | success % | collision rate % (episodes with contact) | r-r/r-h/r-static "
        "| robots at goal % | time to goal (s) | path length (m) | min sep robot-robot (m) | min sep robot-human (m) "
        "| min clearance static (m) | timeouts |",
        "|" + "---|" * 12,
    ]
    for variant, per_delay in result["rows"].items():
        for delay, row in per_delay.items():
            rate = 100.0 - row["collision_free_pct"] if row["collision_free_pct"] is not None else None
            lines.append("| " + " | ".join([
                variant, delay, _fmt(row["success_pct"], 0), _fmt(rate, 0),
                _kinds(row["episodes_with_collision_by_kind"]),
                _fmt(row["robots_at_goal_pct"], 0), _fmt(row["time_to_goal_s"], 1), _fmt(row["path_length_m"], 1),
                _fmt(row["min_sep_robot_robot_m"]), _fmt(row["min_sep_robot_human_m"]),
                _fmt(row["min_clearance_robot_static_m"]), str(row["timeouts"]),
            ]) + " |")
    return "\n".join(lines)


def scale_table(result: dict) -> str:
    robots = result["robots"]
    lines = ["| humans \\ robots | " + " | ".join(str(r) for r in robots) + " | max real-time robots |",
             "|" + "---|" * (len(robots) + 2)]
    for k, humans in enumerate(result["humans"]):
        cells = [f"{p50:.1f} ({p99:.1f})" for p50, p99 in zip(result["cycle_ms"][k], result["cycle_ms_p99"][k])]
        most = result["max_realtime_robots_by_humans"][str(humans)]
        lines.append(f"| {humans} | " + " | ".join(cells) + f" | {most} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("delay", "scale", "baselines"):
        print(__doc__, file=sys.stderr)
        return 2
    with open(argv[1], encoding="utf-8") as handle:
        text = handle.read().strip().splitlines()[-1]
    result = json.loads(text)
    print({"delay": delay_table, "scale": scale_table, "baselines": baselines_table}[argv[0]](result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
