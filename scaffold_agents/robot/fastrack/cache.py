"""Value tables on disk, keyed by a hash of everything they depend on.

File: ``<cache_dir>/fastrack-<key>.npz`` with key = hash(FastrackParams, SolverSettings,
TABLE_VERSION). Writes go to a temporary file in the same directory, fsynced, then renamed
over the final name (atomic on POSIX), so robot processes starting together never read a
half-written file; while one process computes, the others wait on an advisory lock (bounded)
and then load its result. A file that fails to load or to validate is recomputed, not trusted.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from scaffold_agents.robot.fastrack.grid import Grid2D
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.fastrack.tracking_error_bound import (
    AxisSolution,
    FastrackSolution,
    SolverSettings,
    compute_solution,
)

# Bump when the meaning of the tables changes (solver, coordinates, file layout).
TABLE_VERSION = 2
LOCK_WAIT_S = 60.0


def default_cache_dir() -> Path:
    """``$SCAFFOLD_CACHE_DIR/fastrack`` if set, else ``~/.cache/scaffold-agents/fastrack``."""
    root = os.environ.get("SCAFFOLD_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "scaffold-agents"
    return base / "fastrack"


def cache_key(params: FastrackParams, settings: SolverSettings) -> str:
    return params.key({"settings": settings.as_dict(), "version": TABLE_VERSION})


def cache_path(params: FastrackParams, settings: SolverSettings, cache_dir: str | Path | None = None) -> Path:
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return directory / f"fastrack-{cache_key(params, settings)}.npz"


def _to_arrays(solution: FastrackSolution, key: str) -> dict[str, np.ndarray]:
    meta = {
        "key": key,
        "version": TABLE_VERSION,
        "params": dataclasses.asdict(solution.params),
        "settings": solution.settings.as_dict(),
        "compute_s": solution.compute_s,
        "axes": [
            {
                "grid": ax.grid.as_dict(),
                "level": ax.level,
                "value_cap": ax.value_cap,
                "bound_terms": ax.bound_terms,
                "horizon_s": ax.horizon_s,
                "last_period_rise_m": ax.last_period_rise_m,
                "converged": ax.converged,
            }
            for ax in solution.axes
        ],
    }
    arrays = {"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)}
    for g, ax in enumerate(solution.axes):
        arrays[f"hold_values_{g}"] = ax.hold_values
        arrays[f"controls_{g}"] = ax.controls
    return arrays


def _from_arrays(arrays, params: FastrackParams, settings: SolverSettings,
                 key: str) -> tuple[tuple[AxisSolution, ...], float]:
    meta = json.loads(bytes(arrays["meta"]).decode())
    if meta.get("key") != key or meta.get("version") != TABLE_VERSION:
        raise ValueError("cache file is for other parameters or another table version")
    axes = []
    for g, game in enumerate(params.games()):
        info = meta["axes"][g]
        grid = Grid2D(**info["grid"])
        hold_values = np.asarray(arrays[f"hold_values_{g}"], dtype=float)
        controls = np.asarray(arrays[f"controls_{g}"], dtype=float)
        if hold_values.shape != (len(controls), *grid.shape):
            raise ValueError("table shape does not match its grid")
        if not (np.all(np.isfinite(hold_values)) and np.all(np.isfinite(controls))):
            raise ValueError("non-finite values in the tables")
        terms = {k: float(v) for k, v in info["bound_terms"].items()}
        if not all(np.isfinite(v) and v >= 0 for v in terms.values()):
            raise ValueError("bad bound terms")
        axes.append(
            AxisSolution(
                game=game,
                grid=grid,
                controls=controls,
                hold_values=hold_values,
                level=float(info["level"]),
                value_cap=float(info["value_cap"]),
                bound_terms=terms,
                horizon_s=float(info["horizon_s"]),
                last_period_rise_m=float(info["last_period_rise_m"]),
                converged=bool(info["converged"]),
            )
        )
    return tuple(axes), float(meta["compute_s"])


def _load(path: Path, params: FastrackParams, settings: SolverSettings, key: str):
    with np.load(path, allow_pickle=False) as arrays:
        return _from_arrays(arrays, params, settings, key)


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
    key = cache_key(params, settings)
    path = cache_path(params, settings, cache_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    def hit(status: str) -> FastrackSolution | object | None:
        try:
            axes, compute_s = _load(path, params, settings, key)
        except FileNotFoundError:
            return None
        except Exception:  # noqa: BLE001 - any unreadable or invalid file is recomputed
            return None if status == "quiet" else _CORRUPT
        return FastrackSolution(
            params=params,
            settings=settings,
            axes=axes,
            margin_m=margin_m,
            compute_s=compute_s,
            cache_path=str(path),
            loaded_from_cache=True,
            extra={"cache": "hit", "load_s": time.perf_counter() - started},
        )

    found = hit("check")
    if isinstance(found, FastrackSolution):
        return found
    status = "corrupt" if found is _CORRUPT else "miss"
    lock_path = path.with_suffix(".lock")
    with open(lock_path, "a+") as lock:
        _lock_bounded(lock)
        try:
            # Someone else may have written it while we waited.
            again = hit("quiet")
            if isinstance(again, FastrackSolution):
                return again
            solution = compute_solution(params, settings, margin_m)
            _write_atomically(path, _to_arrays(solution, key))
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


_CORRUPT = object()


def _lock_bounded(handle) -> None:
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
