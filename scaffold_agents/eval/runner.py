"""Many seeded episodes in parallel, and the statistics the benchmarks report.

:func:`run_many` spreads ``(fleet, seed, options)`` jobs over worker processes
(``multiprocessing``, one per core by default). A worker keeps the blocks'
shared parts (the predictor's model, compiled kernels, FaSTrack tables)
between the episodes it runs, so each episode pays only for its own flight.
Each job returns :meth:`EpisodeResult.summary` (plain data); :func:`aggregate`
turns a list of them into the table rows of ``docs/results.md``.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from scaffold_agents.runtime.config import Fleet

if TYPE_CHECKING:  # the episode module loads in the workers only
    from scaffold_agents.eval.episode import EpisodeOptions


@dataclass(frozen=True)
class Job:
    fleet_json: str
    seed: int
    options: EpisodeOptions
    humans: str = "random"  # scenario.episode: new walkers per seed, or the file's own
    tag: str = ""


def job(fleet: Fleet, seed: int, options, humans: str = "random", tag: str = "") -> Job:
    return Job(fleet.model_dump_json(), int(seed), options, humans, tag)


def _init_worker() -> None:
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger("scaffold").setLevel(logging.ERROR)


def run_job(item: Job) -> dict:
    from scaffold_agents.eval.episode import run_episode
    from scaffold_agents.eval.scenario import episode

    fleet = Fleet.model_validate_json(item.fleet_json)
    spec = episode(fleet, item.seed, humans=item.humans)
    cpu = time.process_time()
    result = run_episode(spec.fleet, spec.seed, item.options)
    summary = result.summary()
    summary["cpu_time_s"] = round(time.process_time() - cpu, 3)
    summary["tag"] = item.tag
    summary["plan_compute_ms_p50"] = (float(np.percentile(result.plan_compute_ms, 50))
                                      if result.plan_compute_ms else None)
    return summary


def _load_rows(path: Path | None) -> dict[tuple[str, int], dict]:
    if path is None or not path.exists():
        return {}
    rows = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
            rows[(row["tag"], int(row["seed"]))] = row
        except (ValueError, KeyError):
            continue  # a line cut short by an interrupted run
    return rows


def run_many(jobs: list[Job], workers: int | None = None,
             progress: Callable[[int, int, dict], None] | None = None, rows_file: Path | None = None) -> list[dict]:
    """Run every job; results in job order. ``workers=1`` runs in this process.

    With ``rows_file`` every finished episode is appended to it (JSON lines) as it
    ends, and episodes already there (same tag and seed) are not run again: an
    interrupted sweep resumes where it stopped.
    """
    results: list[dict | None] = [None] * len(jobs)
    done_before = _load_rows(rows_file)
    todo = []
    for k, item in enumerate(jobs):
        found = done_before.get((item.tag, item.seed))
        if found is not None:
            results[k] = {**found, "resumed": True}
        else:
            todo.append((k, item))
    sink = rows_file.open("a", encoding="utf-8") if rows_file is not None else None

    def finished(k: int, summary: dict, done: int) -> None:
        results[k] = summary
        if sink is not None:
            sink.write(json.dumps(summary) + "\n")
            sink.flush()
        if progress:
            progress(done, len(jobs), summary)

    try:
        done = len(jobs) - len(todo)
        workers = workers or min(max(1, len(todo)), os.cpu_count() or 1)
        if workers <= 1:
            _init_worker()
            for k, item in todo:
                done += 1
                finished(k, run_job(item), done)
        elif todo:
            context = multiprocessing.get_context("fork")
            with context.Pool(workers, initializer=_init_worker) as pool:
                for k, summary in pool.imap_unordered(_indexed, todo, chunksize=1):
                    done += 1
                    finished(k, summary, done)
    finally:
        if sink is not None:
            sink.close()
    return results  # type: ignore[return-value]


def _indexed(pair: tuple[int, Job]) -> tuple[int, dict]:
    k, item = pair
    return k, run_job(item)


def stderr_progress(label: str) -> Callable[[int, int, dict], None]:
    started = time.monotonic()

    def report(done: int, total: int, summary: dict) -> None:
        elapsed = time.monotonic() - started
        print(f"[{label}] {done}/{total} {summary.get('tag', '')} seed {summary['seed']}: {summary['outcome']}, "
              f"collisions {summary['collisions']}, at goal {summary['robots_at_goal']}/{summary['robots']} "
              f"({elapsed:.0f} s elapsed)", file=sys.stderr, flush=True)

    return report


def _values(rows: Iterable[dict], key: str) -> list[float]:
    return [float(r[key]) for r in rows if r.get(key) is not None]


def _mean(values: list[float]) -> float | None:
    return round(float(np.mean(values)), 3) if values else None


def _min(values: list[float]) -> float | None:
    return round(float(np.min(values)), 3) if values else None


def aggregate(rows: list[dict]) -> dict:
    """One table row from a list of episode summaries."""
    n = len(rows)
    kinds = ("robot_robot", "robot_human", "robot_static")
    with_kind = {k: sum(1 for r in rows if (r["collisions"][k] or 0) > 0) for k in kinds}
    contacts = {k: sum(int(r["collisions"][k] or 0) for r in rows) for k in kinds}
    return {
        "episodes": n,
        "collision_free_pct": round(100.0 * sum(r["collision_free"] for r in rows) / n, 2) if n else None,
        "success_pct": round(100.0 * sum(r["success"] for r in rows) / n, 2) if n else None,
        "episodes_with_collision_by_kind": with_kind,
        "collisions_by_kind": contacts,
        "timeouts": sum(1 for r in rows if r["outcome"] != "completed"),
        "robots_at_goal_pct": round(100.0 * sum(r["robots_at_goal"] for r in rows)
                                    / max(1, sum(r["robots"] for r in rows)), 2),
        "min_sep_robot_robot_m": _min(_values(rows, "min_sep_robot_robot_m")),
        "min_sep_robot_robot_m_mean": _mean(_values(rows, "min_sep_robot_robot_m")),
        "min_sep_robot_human_m": _min(_values(rows, "min_sep_robot_human_m")),
        "min_sep_robot_human_m_mean": _mean(_values(rows, "min_sep_robot_human_m")),
        "min_clearance_robot_static_m": _min(_values(rows, "min_clearance_robot_static_m")),
        "time_to_goal_s": _mean(_values(rows, "time_to_goal_s_mean")),
        "mission_time_s": _mean(_values(rows, "mission_time_s")),
        "path_length_m": _mean(_values(rows, "path_length_m_mean")),
        "teb_violations": sum(int(r["teb_violations"] or 0) for r in rows),
        # Reference-box overlaps (the safety contract), over the episodes that measured it.
        "reference_conflict_episodes": sum(1 for r in rows if (r.get("reference_conflicts") or 0) > 0),
        "reference_conflicts_measured_on": sum(1 for r in rows if r.get("reference_conflicts") is not None),
        "reference_min_gap_m": _min(_values(rows, "reference_min_gap_m")),
        "message_age_ms_p99": _mean(_values(rows, "message_age_ms_p99")),
        "cpu_time_s_per_episode": _mean(_values(rows, "cpu_time_s")),
        "sim_time_s_per_episode": _mean(_values(rows, "sim_time_s")),
    }


def aggregate_outcomes(rows: list[dict]) -> dict:
    """A scene table row: safety and success with landings near the goal, stuck time, timeout causes.

    ``success_pct``: episodes that ended with every robot at its goal or landed near it and no
    contact; ``landed_near_goal_pct`` and ``robots_home_pct``: of the robots;
    ``timeouts_by_cause``: robots not home at a timeout, by cause (docs/metrics.md).
    """
    from scaffold_agents.eval.outcomes import CAUSES

    base = aggregate(rows)
    robots = max(1, sum(r["robots"] for r in rows))
    causes = dict.fromkeys(CAUSES, 0)
    for r in rows:
        for cause in r["timeout_causes"].values():
            causes[cause] += 1
    stuck = _values(rows, "stuck_s")
    return {
        "episodes": base["episodes"],
        "collision_free_pct": base["collision_free_pct"],
        "success_pct": round(100.0 * sum(r["success_home"] for r in rows) / len(rows), 2) if rows else None,
        "robots_home_pct": round(100.0 * sum(r["robots_home"] for r in rows) / robots, 2),
        "landed_near_goal_pct": round(100.0 * sum(r["robots_landed_near_goal"] for r in rows) / robots, 2),
        "timeouts": base["timeouts"],
        "timeouts_by_cause": causes,
        "stuck_s_p99": round(float(np.percentile(stuck, 99)), 2) if stuck else None,
        "time_to_goal_s": base["time_to_goal_s"],
        "episodes_with_collision_by_kind": base["episodes_with_collision_by_kind"],
        "min_sep_robot_robot_m": base["min_sep_robot_robot_m"],
        "min_sep_robot_human_m": base["min_sep_robot_human_m"],
        "cpu_time_s_per_episode": base["cpu_time_s_per_episode"],
    }
