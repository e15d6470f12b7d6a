"""How much a pose older than the tables assume grows the tracking error bound.

The tables are built for a pose at most ``L0 = pose_latency_s`` old. The
controller predicts the present from an older pose (age ``L > L0``) by replaying
its own commands, so only the disturbance over the extra ``dL = L - L0`` is
unknown. Per axis, with d_v, d_a the disturbance bounds, v_p the planner speed
and ``a = min(|accel_min|, accel_max) - d_a`` the net authority:

- the predicted position may be off by ``d_v dL + d_a (L^2 - L0^2) / 2``;
- in the game the extra age acts as a larger relative-speed bound,
  ``beta(L) = v_p + d_v + (L + lag) d_a``, and the invariant level grows like
  ``beta^2 / a`` (the closed-form bound of the continuous game), scaled by how
  much the computed bound exceeds that closed form for ``L0`` (>= 1).

The sum is the growth; ``tracking_error_bound_m + growth`` bounds the error of a
tracker acting on an ``L``-old pose. Zero for ``L <= L0``.
"""

from __future__ import annotations

import numpy as np

from scaffold_agents.robot.fastrack.tracking_error_bound import AXIS_GROUP, FastrackSolution


def latency_growth_m(solution: FastrackSolution, pose_age_s: float) -> np.ndarray:
    """(3,) metres to add to ``solution.tracking_error_bound_m`` for a pose ``pose_age_s`` old."""
    params = solution.params
    l0 = params.pose_latency_s
    age = float(pose_age_s)
    if not np.isfinite(age):
        raise ValueError("pose age must be finite")
    if age <= l0:
        return np.zeros(3)
    bound = solution.tracking_error_bound_m
    out = np.zeros(3)
    for axis, group in enumerate(AXIS_GROUP):
        game = solution.axes[group].game
        d_v, d_a = game.disturbance_velocity, game.disturbance_accel
        authority = min(-game.accel_min, game.accel_max) - d_a
        beta0 = game.planner_speed + d_v + (l0 + game.lag_s) * d_a
        beta = game.planner_speed + d_v + (age + game.lag_s) * d_a
        closed_form0 = beta0 * beta0 / authority
        ratio = max(1.0, float(bound[axis]) / closed_form0) if closed_form0 > 0 else 1.0
        game_growth = ratio * (beta * beta - beta0 * beta0) / authority
        drift = d_v * (age - l0) + d_a * (age * age - l0 * l0) / 2.0
        out[axis] = game_growth + drift
    return out


def blind_drift_m(solution: FastrackSolution, seconds_without_pose: float) -> np.ndarray:
    """(3,) metres a drone holding on its onboard estimator may drift in ``seconds_without_pose``.

    The IMU cannot feel the velocity disturbance, so the onboard estimate (and the drone
    with it) may drift by ``d_v t + d_a t^2 / 2`` from where the last pose put it; the
    tracking error bound comes on top of it.
    """
    t = max(0.0, float(seconds_without_pose))
    out = np.zeros(3)
    for axis, group in enumerate(AXIS_GROUP):
        game = solution.axes[group].game
        out[axis] = game.disturbance_velocity * t + game.disturbance_accel * t * t / 2.0
    return out
