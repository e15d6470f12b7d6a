"""FaSTrack for SCAFFOLD: the tracking error bound (TEB) and the optimal tracking controller.

A pure library (numpy / scipy / numba): plain data in, arrays out. The public API:

    params = FastrackParams.from_robot_type(robot_type)          # what the tables depend on
    solution = load_or_compute(params, margin_m=robot_type.teb_margin_m)
    solution.tracking_error_bound_m                              # (3,) x, y, z half-widths, metres
    controller = TrackingController(solution, ActuatorMap.from_robot_type(robot_type))
    roll_deg, pitch_deg, thrust_pwm = controller.control(position, velocity, ref_position, ref_velocity)

or, in one go, ``solution, controller = for_robot_type(robot_type)``. See docs/fastrack.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from scaffold_agents.robot.fastrack.cache import default_cache_dir, load_or_compute
from scaffold_agents.robot.fastrack.params import GRAVITY_MPS2, AxisGame, FastrackParams
from scaffold_agents.robot.fastrack.tracking_error_bound import FastrackSolution, SolverSettings

if TYPE_CHECKING:  # the controller pulls in numba: imported lazily, below
    from scaffold_agents.robot.fastrack.controller import TrackingController

__all__ = [
    "GRAVITY_MPS2",
    "ActuatorMap",
    "AxisGame",
    "BatchTrackingController",
    "FastrackParams",
    "FastrackSolution",
    "SolverSettings",
    "TrackingController",
    "default_cache_dir",
    "for_robot_type",
    "load_or_compute",
]


_CONTROLLER_NAMES = ("ActuatorMap", "BatchTrackingController", "TrackingController")


def __getattr__(name: str):
    # The controller pulls in numba; load it only when someone asks for it.
    if name in _CONTROLLER_NAMES:
        from scaffold_agents.robot.fastrack import controller

        return getattr(controller, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def for_robot_type(robot_type, cache_dir: str | Path | None = None) -> "tuple[FastrackSolution, TrackingController]":
    """The solution (from cache or computed) and a fresh controller for one robot type."""
    from scaffold_agents.robot.fastrack.controller import ActuatorMap, TrackingController

    solution = load_or_compute(
        FastrackParams.from_robot_type(robot_type), cache_dir=cache_dir, margin_m=float(robot_type.teb_margin_m)
    )
    return solution, TrackingController(solution, ActuatorMap.from_robot_type(robot_type))
