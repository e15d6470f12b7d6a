"""The solution's tables as plain named arrays and back, and the key they are filed under.

What the table cache stores (``scaffold_agents/robot/teb_cache.py`` does the files): one
``meta`` array (JSON bytes: the key, the table version, the per-axis numbers) and the
``hold_values_<g>`` and ``controls_<g>`` tables of each axis group. Reading checks
everything it depends on, so a stale or damaged file is refused, not trusted.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping

import numpy as np

from scaffold_agents.robot.fastrack.grid import Grid2D
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.fastrack.tracking_error_bound import AxisSolution, FastrackSolution, SolverSettings

# Bump when the meaning of the tables changes (solver, coordinates, file layout).
TABLE_VERSION = 2


def table_key(params: FastrackParams, settings: SolverSettings) -> str:
    """A hash of everything the tables depend on: the parameters, the solver settings, the table version."""
    return params.key({"settings": settings.as_dict(), "version": TABLE_VERSION})


def solution_arrays(solution: FastrackSolution, key: str) -> dict[str, np.ndarray]:
    """The solution's tables and numbers as named arrays (``np.savez`` writes them as they are)."""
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


def axes_from_arrays(arrays: Mapping[str, np.ndarray], params: FastrackParams,
                     key: str) -> tuple[tuple[AxisSolution, AxisSolution], float]:
    """The axis solutions and the compute time back from :func:`solution_arrays`' output.

    Raises ``ValueError`` (or ``KeyError``) when the arrays are for another key or table
    version, or their shapes or numbers are not valid tables.
    """
    meta = json.loads(bytes(arrays["meta"]).decode())
    if meta.get("key") != key or meta.get("version") != TABLE_VERSION:
        raise ValueError("cache file is for other parameters or another table version")
    axes: list[AxisSolution] = []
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
    xy, z = axes
    return (xy, z), float(meta["compute_s"])
