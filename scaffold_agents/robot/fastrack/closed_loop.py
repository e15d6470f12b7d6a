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


def _lag_toward(tilt: np.ndarray, tilt_cmd: np.ndarray, decay: float, lag_model: str) -> np.ndarray:
    """The attitude a first-order lag reaches from ``tilt`` toward ``tilt_cmd`` after a decay factor ``decay``:
    on the angle (``"angle"``) or on g tan(angle) (``"accel"``)."""
    if lag_model == "angle":
        return tilt_cmd + (tilt - tilt_cmd) * decay
    return np.arctan(np.tan(tilt_cmd) + (np.tan(tilt) - np.tan(tilt_cmd)) * decay)


class _Episodes:
    """Every episode's plant, planner point, adversary and delayed-pose history, advanced in lock step."""

    def __init__(self, solution: FastrackSolution, plant: Plant, n: int, rng: np.random.Generator,
                 adversaries: tuple[str, ...]) -> None:
        self.plant, self.n, self.rng = plant, n, rng
        self.period = 1.0 / plant.control_rate_hz
        self.dt = self.period / plant.substeps
        self.tau = plant.attitude_time_constant_s
        self.lag = np.array([self.tau, self.tau, 0.0])
        grads = [np.gradient(a.values, a.grid.dr, a.grid.dv) for a in solution.axes]
        self.grad_r = _Lookup(solution, (grads[0][0], grads[1][0]))
        self.grad_v = _Lookup(solution, (grads[0][1], grads[1][1]))
        self._start_at_rest(solution)
        self._draw_adversaries(solution, adversaries)
        self.max_error = np.zeros((n, 3))
        self.t = 0.0

    def _start_at_rest(self, solution: FastrackSolution) -> None:
        """Initial state inside the level set, at rest in attitude (alpha = 0), history consistent."""
        n, dt = self.n, self.dt
        zeta_r, zeta_v = _sample_initial_states(solution, self.rng, n)
        self.vel = zeta_v.copy()
        self.ref = np.zeros((n, 3))
        self.ref[:, 2] = 1.0
        self.pos = self.ref + zeta_r - self.lag * zeta_v
        self.tilt = np.zeros((n, 2))  # actual pitch (x), roll (y) in rad
        self.delay = delay = int(round(self.plant.pose_latency_s / dt))
        # Ring buffer of past (position, velocity) at substep resolution: constant-velocity past.
        self.past = np.empty((delay + 1, n, 2, 3))
        for k in range(delay + 1):
            back = (delay - k) * dt
            self.past[k, :, 0] = self.pos - self.vel * back
            self.past[k, :, 1] = self.vel
        self.head = delay  # index of the newest entry

    def _draw_adversaries(self, solution: FastrackSolution, adversaries: tuple[str, ...]) -> None:
        """One adversary per episode, in turn, and its random parameters."""
        n, rng = self.n, self.rng
        self.adversary = adversary = np.array([adversaries[i % len(adversaries)] for i in range(n)])
        self.is_game = (adversary == "game")[:, None]
        self.is_reverse = (adversary == "reverse_every_step")[:, None]
        self.is_dwell = (adversary == "random_dwell")[:, None]
        self.is_square = (adversary == "square_wave")[:, None]
        self.is_random = (adversary == "random")[:, None]
        self.planner_sign = rng.choice([-1.0, 1.0], size=(n, 3))
        self.dwell_mean = rng.uniform(self.period, 1.0, size=(n, 1))
        worst_period = max(a.game.worst_case_period() for a in solution.axes)
        self.square_period = rng.uniform(0.3, 3.0, size=(n, 1)) * worst_period
        self.square_phase = rng.uniform(0, 2 * math.pi, size=(n, 3))
        self.random_signs = rng.choice([-1.0, 1.0], size=(3, n, 3))
        self.w = self.planner_sign * self.plant.planner_speed_mps

    def delayed_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) as the controller sees them: ``pose_latency_s`` old."""
        oldest = (self.head + 1) % (self.delay + 1)
        return self.past[oldest, :, 0], self.past[oldest, :, 1]

    def _disturb(self, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The adversaries' move at the true state: sets the planner velocity ``w``, returns (d_v, d_a)."""
        plant, n, lag = self.plant, self.n, self.lag
        v_p, dv_bar, da_bar = plant.planner_speed_mps, plant.disturbance_velocity_mps, plant.disturbance_accel_mps2
        # The value gradient at the true state says what hurts.
        true_zeta_r = self.pos - self.ref + lag * self.vel
        true_zeta_v = self.vel + lag * alpha
        gr = self.grad_r(true_zeta_r, true_zeta_v)
        gv = self.grad_v(true_zeta_r, true_zeta_v)
        outward = np.where(true_zeta_r - lag * true_zeta_v >= 0, 1.0, -1.0)
        push_r = np.where(gr != 0, np.sign(gr), outward)
        push_a = np.where(lag * gr + gv != 0, np.sign(lag * gr + gv), outward)
        d_v = dv_bar * push_r
        d_a = da_bar * push_a
        flip = self.rng.random((n, 1)) < self.dt / self.dwell_mean
        self.planner_sign = np.where(self.is_dwell & flip, -self.planner_sign, self.planner_sign)
        square = np.sign(np.sin(2 * math.pi * self.t / self.square_period + self.square_phase))
        flips = self.rng.random((3, n, 3)) < 0.05
        self.random_signs = np.where(flips, -self.random_signs, self.random_signs)
        self.w = v_p * np.select(
            [self.is_game, self.is_square, self.is_random],
            [-push_r, np.where(square == 0, 1.0, square), self.random_signs[0]],
            self.planner_sign,
        )
        d_v = np.where(self.is_random, dv_bar * self.random_signs[1], d_v)
        d_a = np.where(self.is_random, da_bar * self.random_signs[2], d_a)
        return d_v, d_a

    def substep(self, tilt_cmd: np.ndarray, accel_z: np.ndarray) -> None:
        """Advance one substep under the held command: adversaries, integration, error, pose history."""
        dt, tau, g = self.dt, self.tau, GRAVITY_MPS2
        # Actual acceleration now (true state), for the adversary and the integration.
        tilt_mid = _lag_toward(self.tilt, tilt_cmd, math.exp(-0.5 * dt / tau), self.plant.lag_model) \
            if tau > 0 else tilt_cmd
        alpha = np.stack([g * np.tan(tilt_mid[:, 0]), -g * np.tan(tilt_mid[:, 1]), accel_z], axis=1)
        d_v, d_a = self._disturb(alpha)
        # Integrate one substep (acceleration at the midpoint of the lag response).
        self.pos = self.pos + (self.vel + d_v) * dt + 0.5 * (alpha + d_a) * dt * dt
        self.vel = self.vel + (alpha + d_a) * dt
        self.ref = self.ref + self.w * dt
        self.tilt = _lag_toward(self.tilt, tilt_cmd, math.exp(-dt / tau), self.plant.lag_model) \
            if tau > 0 else tilt_cmd
        self.t += dt
        np.maximum(self.max_error, np.abs(self.pos - self.ref), out=self.max_error)
        self.head = (self.head + 1) % (self.delay + 1)
        self.past[self.head, :, 0] = self.pos
        self.past[self.head, :, 1] = self.vel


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
    n = episodes
    sim = _Episodes(solution, plant, n, np.random.default_rng(seed), adversaries)
    period = sim.period
    steps = int(round(duration_s / period))
    controller = BatchTrackingController(solution, actuator, batch=n, blend=blend)
    controller.reset(-period)
    mode_counts = np.zeros(3)
    max_value = np.full(3, -np.inf)
    for step in range(steps):
        controller.state_in[:, 0], controller.state_in[:, 1] = sim.delayed_state()
        controller.state_in[:, 2] = sim.ref
        controller.state_in[:, 3] = sim.w
        controller.step(now_s=sim.t)
        modes = controller.out_diag[:, :, DIAG_MODE]
        np.maximum(max_value, controller.out_diag[:, :, DIAG_VALUE].max(axis=0), out=max_value)
        mode_counts += [(modes == m).sum() for m in (MODE_SMOOTH, MODE_OPTIMAL, MODE_OUTSIDE)]
        # cflib units (degrees, PWM) back to angles and vertical acceleration, held for the period
        tilt_cmd = np.stack([np.radians(controller.out_cmd[:, 1]), np.radians(controller.out_cmd[:, 0])], axis=1)
        accel_z = controller.out_cmd[:, 2] / plant.pwm_per_newton / plant.mass_kg - GRAVITY_MPS2
        if step > 0:
            sim.planner_sign = np.where(sim.is_reverse, -sim.planner_sign, sim.planner_sign)
        for _ in range(plant.substeps):
            sim.substep(tilt_cmd, accel_z)
        sim.t = (step + 1) * period  # no drift from summing substeps
    max_ratio = sim.max_error / solution.tracking_error_bound_m
    adversary = sim.adversary
    by_adversary = {name: max_ratio[adversary == name].max(axis=0) for name in adversaries if (adversary == name).any()}
    total = mode_counts.sum()
    return MonteCarloResult(
        episodes=n,
        control_steps=n * steps,
        duration_s=steps * period,
        max_error_m=sim.max_error.max(axis=0),
        max_error_ratio=max_ratio.max(axis=0),
        max_error_ratio_by_adversary=by_adversary,
        max_value_over_level=max_value - np.array([solution.axis(i).level for i in range(3)]),
        mode_fractions={"smooth": mode_counts[0] / total, "optimal": mode_counts[1] / total,
                        "outside": mode_counts[2] / total},
        wall_s=time.perf_counter() - started,
    )
