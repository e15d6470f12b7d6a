"""What the fast-time sweeps share (``scaffold bench delay``, ``scaffold bench scenes``).

Parsing ``--delays``, the episode options of a delay (jitter a fraction of it),
what a planning cycle is charged, running the jobs with progress on stderr,
and the sweep's own figures (wall time, episodes per minute, CPU per episode).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from scaffold_agents.errors import UserError

JITTER_FRACTION = 0.25


def parse_delays(text: str) -> list[float]:
    """``--delays``: one-way delays in ms, comma separated, none negative."""
    try:
        delays = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UserError(f"--delays must be numbers in ms separated by commas, not {text!r}") from None
    if not delays or any(d < 0 for d in delays):
        raise UserError("--delays needs at least one delay, none negative")
    return delays


def compute_charge(compute_ms: float | None) -> str | float:
    """The ``EpisodeOptions.compute`` of ``--compute-ms``: measured CPU time, or fixed seconds."""
    if compute_ms is not None and compute_ms < 0:
        raise UserError("--compute-ms must not be negative")
    return compute_ms / 1e3 if compute_ms is not None else "cpu"


def compute_label(compute_ms: float | None) -> str:
    return "measured CPU time per cycle" if compute_ms is None else f"{compute_ms:g} ms per cycle"


def delay_options(delay_ms: float, compute: str | float, scope: str = "peers", variant: str = "scaffold",
                  jitter_fraction: float = JITTER_FRACTION, loss: float = 0.0):
    """Episode options for one delay: jitter ``jitter_fraction`` of it, on ``scope``."""
    from scaffold_agents.eval.episode import EpisodeOptions

    return EpisodeOptions(variant=variant, delay_s=delay_ms / 1e3, jitter_s=delay_ms / 1e3 * jitter_fraction,
                          loss=loss, compute=compute, delay_scope=scope)


def run_timed(jobs: list, label: str, workers: int | None, rows: str | None) -> tuple[list[dict], float]:
    """Every job through ``run_many`` with progress on stderr: (rows in job order, wall seconds)."""
    from scaffold_agents.eval.runner import run_many, stderr_progress

    started = time.monotonic()
    done = run_many(jobs, workers=workers, progress=stderr_progress(label), rows_file=Path(rows) if rows else None)
    return done, time.monotonic() - started


def sweep_stats(rows: list[dict], wall: float, workers: int | None, jobs: int) -> dict:
    """The sweep's cost: episodes (and how many came from ``--rows``), wall time, rate, CPU."""
    fresh = sum(1 for r in rows if not r.get("resumed"))
    return {
        "episodes": len(rows),
        "episodes_resumed_from_rows": len(rows) - fresh,
        "wall_time_s": round(wall, 1),
        "episodes_per_minute": round(60.0 * fresh / wall, 2) if wall > 0 else None,
        "cpu_time_s_per_episode": round(sum(r["cpu_time_s"] for r in rows) / len(rows), 2),
        "sim_time_s_per_episode": round(sum(r["sim_time_s"] for r in rows) / len(rows), 2),
        "workers": workers or min(jobs, os.cpu_count() or 1),
    }


def ratio_to_first(values: list) -> list:
    """Each value over the first (the 0 ms figure of a delay sweep); None where either is missing."""
    first = values[0] if values else None
    return [round(v / first, 3) if v and first else None for v in values]
