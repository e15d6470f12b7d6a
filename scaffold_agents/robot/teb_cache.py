"""The FaSTrack tables on disk, keyed by a hash of everything they depend on.

File: ``<cache_dir>/fastrack-<key>.npz`` with key = :func:`~scaffold_agents.robot.fastrack.tables.table_key`
(FastrackParams, SolverSettings, table version). Writes go to a temporary file in the same
directory, fsynced, then renamed over the final name (atomic on POSIX), so robot processes
starting together never read a half-written file; while one process computes, the others
wait on an advisory lock (bounded) and then load its result. A file that fails to load or to
validate is recomputed, not trusted. The FaSTrack block itself touches no file: this module
is its only way to the disk and to ``$SCAFFOLD_CACHE_DIR``.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.fastrack.tables import axes_from_arrays, solution_arrays, table_key
from scaffold_agents.robot.fastrack.tracking_error_bound import FastrackSolution, SolverSettings, compute_solution

if TYPE_CHECKING:  # the controller pulls in numba: imported where it is used, so `scaffold teb` starts fast
    from scaffold_agents.robot.fastrack.controller import TrackingController

LOCK_WAIT_S = 60.0


def default_cache_dir() -> Path:
    """``$SCAFFOLD_CACHE_DIR/fastrack`` if set, else ``~/.cache/scaffold-agents/fastrack``."""
    root = os.environ.get("SCAFFOLD_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "scaffold-agents"
    return base / "fastrack"


def cache_path(params: FastrackParams, settings: SolverSettings, cache_dir: str | Path | None = None) -> Path:
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return directory / f"fastrack-{table_key(params, settings)}.npz"


def load_or_compute(
    params: FastrackParams,
    cache_dir: str | Path | None = None,
    margin_m: float = 0.0,
    settings: SolverSettings | None = None,
) -> FastrackSolution:
    """The solution for ``params``: from the cache if a valid file is there, else computed and stored.

    ``margin_m`` (the robot type's ``teb_margin_m``) is added to every half-width; it does not
    change the tables, so it is not part of the key. ``extra["cache"]`` says what happened:
    "hit", "miss" or "corrupt" (a file was there but not valid, so it was recomputed).
    """
    settings = settings or SolverSettings()
    path = cache_path(params, settings, cache_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    found, status = _stored(path, params, settings, margin_m, started)
    if found is not None:
        return found
    with open(path.with_suffix(".lock"), "a+") as lock:
        _lock_bounded(lock)
        try:
            # Someone else may have written it while we waited.
            again, _ = _stored(path, params, settings, margin_m, started)
            if again is not None:
                return again
            solution = compute_solution(params, settings, margin_m)
            _write_atomically(path, solution_arrays(solution, table_key(params, settings)))
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return FastrackSolution(
        params=params,
        settings=settings,
        axes=solution.axes,
        margin_m=margin_m,
        compute_s=solution.compute_s,
        cache_path=str(path),
        loaded_from_cache=False,
        extra={"cache": status},
    )


def for_robot_type(robot_type, cache_dir: str | Path | None = None) -> "tuple[FastrackSolution, TrackingController]":
    """The solution (from cache or computed) and a fresh controller for one robot type."""
    from scaffold_agents.robot.fastrack.controller import ActuatorMap, TrackingController

    solution = load_or_compute(
        FastrackParams.from_robot_type(robot_type), cache_dir=cache_dir, margin_m=float(robot_type.teb_margin_m)
    )
    return solution, TrackingController(solution, ActuatorMap.from_robot_type(robot_type))


def _stored(path: Path, params: FastrackParams, settings: SolverSettings, margin_m: float,
            started: float) -> tuple[FastrackSolution | None, str]:
    """The stored solution and "hit"; else None and "miss" (no file) or "corrupt" (a file not valid)."""
    try:
        with np.load(path, allow_pickle=False) as arrays:
            axes, compute_s = axes_from_arrays(arrays, params, table_key(params, settings))
    except FileNotFoundError:
        return None, "miss"
    except Exception:  # noqa: BLE001 - any unreadable or invalid file is recomputed
        return None, "corrupt"
    solution = FastrackSolution(
        params=params,
        settings=settings,
        axes=axes,
        margin_m=margin_m,
        compute_s=compute_s,
        cache_path=str(path),
        loaded_from_cache=True,
        extra={"cache": "hit", "load_s": time.perf_counter() - started},
    )
    return solution, "hit"


def _write_atomically(path: Path, arrays: dict[str, Any]) -> None:
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, **arrays)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise


def _lock_bounded(handle: IO[str]) -> None:
    """Take the lock, waiting at most LOCK_WAIT_S (then go ahead anyway: the write is atomic)."""
    deadline = time.monotonic() + LOCK_WAIT_S
    while True:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
