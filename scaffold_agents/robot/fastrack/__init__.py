"""FaSTrack for SCAFFOLD: the tracking error bound (TEB) and the optimal tracking controller.

A pure library (numpy / scipy / numba): plain data in, arrays out. The public API:

    params = FastrackParams.from_robot_type(robot_type)          # what the tables depend on
    solution = compute_solution(params, SolverSettings(), margin_m=robot_type.teb_margin_m)
    solution.tracking_error_bound_m                              # (3,) x, y, z half-widths, metres
    controller = TrackingController(solution, ActuatorMap.from_robot_type(robot_type))
    roll_deg, pitch_deg, thrust_pwm = controller.control(position, velocity, ref_position, ref_velocity)

The tables on disk (computed once, then loaded): ``scaffold_agents.robot.teb_cache``'s
``load_or_compute(params, margin_m=...)`` or ``for_robot_type(robot_type)``. See docs/fastrack.md.
"""

from __future__ import annotations

from scaffold_agents.robot.fastrack.params import GRAVITY_MPS2, AxisGame, FastrackParams
from scaffold_agents.robot.fastrack.tracking_error_bound import FastrackSolution, SolverSettings, compute_solution

__all__ = [
    "GRAVITY_MPS2",
    "ActuatorMap",
    "AxisGame",
    "BatchTrackingController",
    "FastrackParams",
    "FastrackSolution",
    "SolverSettings",
    "TrackingController",
    "compute_solution",
]


_CONTROLLER_NAMES = ("ActuatorMap", "BatchTrackingController", "TrackingController")


def __getattr__(name: str):
    # The controller pulls in numba; load it only when someone asks for it.
    if name in _CONTROLLER_NAMES:
        from scaffold_agents.robot.fastrack import controller

        return getattr(controller, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
