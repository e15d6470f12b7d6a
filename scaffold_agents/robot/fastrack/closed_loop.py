"""Closed-loop check of the bound: the 6D near-hover quadcopter against an adversarial planner.

The plant (what the robot flies, not what the game assumes):

    p' = v + d_v,  v' = alpha + d_a,  per world axis, |d_v| <= d_v_bar, |d_a| <= d_a_bar,
    alpha_x = g tan(pitch), alpha_y = -g tan(roll), alpha_z = thrust_pwm / pwm_per_newton / m - g,

with roll and pitch following the commanded angles through a first-order lag
(``lag_model="angle"``: the lag acts on the angle, so the acceleration lags slightly
non-linearly, which the controller's model does not know; ``"accel"``: on g tan(angle),
exactly the controller's model). Integrated on ``substeps`` sub-intervals of each control
period; the controller runs every period on the pose ``pose_latency_s`` old and its output,
in cflib units (degrees, PWM), is held until the next call.

The planner point moves with |w_i| <= v_p. Adversaries (one per episode, all axes):

- ``game``: planner and disturbances follow the gradient of the sampled game's value at the
  true state: the worst case the game knows about;
- ``reverse_every_step``: the planner reverses at full speed at every control step (as often
  as it can), disturbances at their bounds in the direction that hurts (value gradient);
- ``random_dwell``: the planner reverses after random dwell times (mean per episode between
  one control period and a second), disturbances as above;
- ``square_wave``: reversals with a fixed period per episode, swept around the worst-case
  oscillation period (resonance), disturbances as above;
- ``random``: planner and both disturbances flip sign at random.

All episodes run in lock step as numpy arrays (and one batched controller call per step).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from scaffold_agents.robot.fastrack.controller import (
    DIAG_MODE,
    DIAG_VALUE,
    MODE_OPTIMAL,
    MODE_OUTSIDE,
    MODE_SMOOTH,
    ActuatorMap,
    BatchTrackingController,
)
from scaffold_agents.robot.fastrack.params import GRAVITY_MPS2
from scaffold_agents.robot.fastrack.tracking_error_bound import AXIS_GROUP, FastrackSolution

ADVERSARIES = ("game", "reverse_every_step", "random_dwell", "square_wave", "random")


@dataclass(frozen=True)
class Plant:
    """The simulated quadcopter and its world (bounds as in the robot type)."""

    mass_kg: float
    pwm_per_newton: float
    pwm_max: int
    attitude_time_constant_s: float
    planner_speed_mps: float
    disturbance_velocity_mps: float
    disturbance_accel_mps2: float
    pose_latency_s: float
    control_rate_hz: float
    lag_model: str = "angle"
    substeps: int = 10

    @classmethod
    def from_robot_type(cls, robot_type, **overrides) -> "Plant":
        fields = dict(
            mass_kg=robot_type.mass_kg,
            pwm_per_newton=robot_type.pwm_per_newton,
            pwm_max=robot_type.pwm_max,
            attitude_time_constant_s=robot_type.attitude_time_constant_s,
            planner_speed_mps=robot_type.planner_speed_mps,
            disturbance_velocity_mps=robot_type.disturbance_velocity_mps,
            disturbance_accel_mps2=robot_type.disturbance_accel_mps2,
            pose_latency_s=robot_type.pose_latency_s,
            control_rate_hz=robot_type.control_rate_hz,
        )
        fields.update(overrides)
        return cls(**fields)


@dataclass
class MonteCarloResult:
    episodes: int
    control_steps: int  # episodes x steps per episode
    duration_s: float
    max_error_m: np.ndarray  # (3,)
    max_error_ratio: np.ndarray  # (3,) largest |p - p_ref| / TEB
    max_error_ratio_by_adversary: dict = field(default_factory=dict)
    mode_fractions: dict = field(default_factory=dict)  # smooth / optimal / outside, over axis-steps
    max_value_over_level: np.ndarray | None = None  # (3,) largest table value seen minus the level
    wall_s: float = 0.0

    def summary(self) -> dict:
        return {
            "episodes": self.episodes,
            "control_steps": self.control_steps,
            "max_error_m": [round(float(x), 5) for x in self.max_error_m],
            "max_error_ratio": [round(float(x), 4) for x in self.max_error_ratio],
            "max_error_ratio_by_adversary": {k: [round(float(x), 4) for x in v]
                                             for k, v in self.max_error_ratio_by_adversary.items()},
            "mode_fractions": {k: round(v, 4) for k, v in self.mode_fractions.items()},
            "max_value_over_level_m": (None if self.max_value_over_level is None
                                       else [round(float(x), 5) for x in self.max_value_over_level]),
            "wall_s": round(self.wall_s, 3),
        }


class _Lookup:
    """Vectorised bilinear lookup of per-group tables at (zeta_r, zeta_v), shape (N, 3)."""

    def __init__(self, solution: FastrackSolution, tables: tuple[np.ndarray, np.ndarray]) -> None:
        self.tables = tables
        self.grids = [a.grid for a in solution.axes]

    def __call__(self, zeta_r: np.ndarray, zeta_v: np.ndarray) -> np.ndarray:
        out = np.empty_like(zeta_r)
        for axis, grp in enumerate(AXIS_GROUP):
            grid, table = self.grids[grp], self.tables[grp]
            fi = np.clip((zeta_r[:, axis] - grid.r_min) / grid.dr, 0, grid.n_r - 1 - 1e-9)
            fj = np.clip((zeta_v[:, axis] - grid.v_min) / grid.dv, 0, grid.n_v - 1 - 1e-9)
            i0 = fi.astype(np.int64)
            j0 = fj.astype(np.int64)
            wi = fi - i0
            wj = fj - j0
            out[:, axis] = (
                (1 - wi) * (1 - wj) * table[i0, j0]
                + wi * (1 - wj) * table[i0 + 1, j0]
                + (1 - wi) * wj * table[i0, j0 + 1]
                + wi * wj * table[i0 + 1, j0 + 1]
            )
        return out


def _sample_initial_states(solution: FastrackSolution, rng: np.random.Generator,
                           n: int) -> tuple[np.ndarray, np.ndarray]:
    """(zeta_r, zeta_v), shape (n, 3), drawn from grid nodes inside each axis' invariant level set."""
    zeta_r = np.empty((n, 3))
    zeta_v = np.empty((n, 3))
    for axis, grp in enumerate(AXIS_GROUP):
        ax = solution.axes[grp]
        i, j = np.nonzero(ax.values <= ax.level)
        pick = rng.integers(0, len(i), n)
        zeta_r[:, axis] = ax.grid.r[i[pick]]
        zeta_v[:, axis] = ax.grid.v[j[pick]]
    return zeta_r, zeta_v


# Over 80 lines. Not yet split into steps: one of the long functions the refactoring issue lists (issue 19).
def run_monte_carlo(
    solution: FastrackSolution,
    actuator: ActuatorMap,
    plant: Plant,
    episodes: int = 1000,
    duration_s: float = 4.0,
    seed: int = 0,
    adversaries: tuple[str, ...] = ADVERSARIES,
    blend: bool = True,
) -> MonteCarloResult:
    """Run ``episodes`` episodes of ``duration_s`` each; report the largest error / TEB per axis."""
    for name in adversaries:
        if name not in ADVERSARIES:
            raise ValueError(f"unknown adversary {name!r} (choose from {', '.join(ADVERSARIES)})")
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    n = episodes
    period = 1.0 / plant.control_rate_hz
    dt = period / plant.substeps
    steps = int(round(duration_s / period))
    g = GRAVITY_MPS2
    tau = plant.attitude_time_constant_s
    lag = np.array([tau, tau, 0.0])
    teb = solution.tracking_error_bound_m
    v_p, dv_bar, da_bar = plant.planner_speed_mps, plant.disturbance_velocity_mps, plant.disturbance_accel_mps2

    grads = [np.gradient(a.values, a.grid.dr, a.grid.dv) for a in solution.axes]
    grad_r = _Lookup(solution, (grads[0][0], grads[1][0]))
    grad_v = _Lookup(solution, (grads[0][1], grads[1][1]))

    # Initial state inside the level set, at rest in attitude (alpha = 0), history consistent.
    zeta_r, zeta_v = _sample_initial_states(solution, rng, n)
    vel = zeta_v.copy()
    ref = np.zeros((n, 3))
    ref[:, 2] = 1.0
    pos = ref + zeta_r - lag * zeta_v
    tilt = np.zeros((n, 2))  # actual pitch (x), roll (y) in rad
    delay = int(round(plant.pose_latency_s / dt))
    # Ring buffer of past (position, velocity) at substep resolution: constant-velocity past.
    past = np.empty((delay + 1, n, 2, 3))
    for k in range(delay + 1):
        back = (delay - k) * dt
        past[k, :, 0] = pos - vel * back
        past[k, :, 1] = vel
    head = delay  # index of the newest entry

    adversary = np.array([adversaries[i % len(adversaries)] for i in range(n)])
    is_game = (adversary == "game")[:, None]
    is_reverse = (adversary == "reverse_every_step")[:, None]
    is_dwell = (adversary == "random_dwell")[:, None]
    is_square = (adversary == "square_wave")[:, None]
    is_random = (adversary == "random")[:, None]
    planner_sign = rng.choice([-1.0, 1.0], size=(n, 3))
    dwell_mean = rng.uniform(period, 1.0, size=(n, 1))
    worst_period = max(a.game.worst_case_period() for a in solution.axes)
    square_period = rng.uniform(0.3, 3.0, size=(n, 1)) * worst_period
    square_phase = rng.uniform(0, 2 * math.pi, size=(n, 3))
    random_signs = rng.choice([-1.0, 1.0], size=(3, n, 3))

    controller = BatchTrackingController(solution, actuator, batch=n, blend=blend)
    controller.reset(-period)
    max_ratio = np.zeros((n, 3))
    max_error = np.zeros((n, 3))
    mode_counts = np.zeros(3)
    max_value = np.full(3, -np.inf)
    w = planner_sign * v_p
    t = 0.0
    for step in range(steps):
        oldest = (head + 1) % (delay + 1)
        controller.state_in[:, 0] = past[oldest, :, 0]
        controller.state_in[:, 1] = past[oldest, :, 1]
        controller.state_in[:, 2] = ref
        controller.state_in[:, 3] = w
        controller.step(now_s=t)
        modes = controller.out_diag[:, :, DIAG_MODE]
        np.maximum(max_value, controller.out_diag[:, :, DIAG_VALUE].max(axis=0), out=max_value)
        mode_counts += [(modes == m).sum() for m in (MODE_SMOOTH, MODE_OPTIMAL, MODE_OUTSIDE)]
        roll_cmd = np.radians(controller.out_cmd[:, 0])
        pitch_cmd = np.radians(controller.out_cmd[:, 1])
        accel_z = controller.out_cmd[:, 2] / plant.pwm_per_newton / plant.mass_kg - g
        tilt_cmd = np.stack([pitch_cmd, roll_cmd], axis=1)
        if step > 0:
            planner_sign = np.where(is_reverse, -planner_sign, planner_sign)
        for sub in range(plant.substeps):
            # Actual acceleration now (true state), for the adversary and the integration.
            if tau > 0:
                if plant.lag_model == "angle":
                    tilt_mid = tilt_cmd + (tilt - tilt_cmd) * math.exp(-0.5 * dt / tau)
                else:
                    tan_mid = np.tan(tilt_cmd) + (np.tan(tilt) - np.tan(tilt_cmd)) * math.exp(-0.5 * dt / tau)
                    tilt_mid = np.arctan(tan_mid)
            else:
                tilt_mid = tilt_cmd
            alpha = np.stack([g * np.tan(tilt_mid[:, 0]), -g * np.tan(tilt_mid[:, 1]), accel_z], axis=1)
            # Adversary: the value gradient at the true state says what hurts.
            true_zeta_r = pos - ref + lag * vel
            true_zeta_v = vel + lag * alpha
            gr = grad_r(true_zeta_r, true_zeta_v)
            gv = grad_v(true_zeta_r, true_zeta_v)
            outward = np.where(true_zeta_r - lag * true_zeta_v >= 0, 1.0, -1.0)
            push_r = np.where(gr != 0, np.sign(gr), outward)
            push_a = np.where(lag * gr + gv != 0, np.sign(lag * gr + gv), outward)
            d_v = dv_bar * push_r
            d_a = da_bar * push_a
            flip = rng.random((n, 1)) < dt / dwell_mean
            planner_sign = np.where(is_dwell & flip, -planner_sign, planner_sign)
            square = np.sign(np.sin(2 * math.pi * t / square_period + square_phase))
            flips = rng.random((3, n, 3)) < 0.05
            random_signs = np.where(flips, -random_signs, random_signs)
            w = v_p * np.select(
                [is_game, is_square, is_random],
                [-push_r, np.where(square == 0, 1.0, square), random_signs[0]],
                planner_sign,
            )
            d_v = np.where(is_random, dv_bar * random_signs[1], d_v)
            d_a = np.where(is_random, da_bar * random_signs[2], d_a)
            # Integrate one substep (acceleration at the midpoint of the lag response).
            pos = pos + (vel + d_v) * dt + 0.5 * (alpha + d_a) * dt * dt
            vel = vel + (alpha + d_a) * dt
            ref = ref + w * dt
            if tau > 0:
                decay = math.exp(-dt / tau)
                if plant.lag_model == "angle":
                    tilt = tilt_cmd + (tilt - tilt_cmd) * decay
                else:
                    tilt = np.arctan(np.tan(tilt_cmd) + (np.tan(tilt) - np.tan(tilt_cmd)) * decay)
            else:
                tilt = tilt_cmd
            t += dt
            error = np.abs(pos - ref)
            np.maximum(max_error, error, out=max_error)
            head = (head + 1) % (delay + 1)
            past[head, :, 0] = pos
            past[head, :, 1] = vel
        t = (step + 1) * period  # no drift from summing substeps
    np.divide(max_error, teb, out=max_ratio)
    by_adversary = {name: max_ratio[adversary == name].max(axis=0) for name in adversaries if (adversary == name).any()}
    total = mode_counts.sum()
    return MonteCarloResult(
        episodes=n,
        control_steps=n * steps,
        duration_s=steps * period,
        max_error_m=max_error.max(axis=0),
        max_error_ratio=max_ratio.max(axis=0),
        max_error_ratio_by_adversary=by_adversary,
        max_value_over_level=max_value - np.array([solution.axis(i).level for i in range(3)]),
        mode_fractions={"smooth": mode_counts[0] / total, "optimal": mode_counts[1] / total,
                        "outside": mode_counts[2] / total},
        wall_s=time.perf_counter() - started,
    )
