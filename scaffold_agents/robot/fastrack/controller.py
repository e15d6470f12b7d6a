"""The FaSTrack tracking controller: value tables in, (roll, pitch, thrust) setpoints out.

One call per control period (the robot's tracking loop):

1. *Predict the present.* The pose is ``pose_age_s`` old; the controller replays the commands it
   sent since (it remembers them) through the attitude-lag model, with no disturbance, to get
   p_hat, v_hat and the actual acceleration alpha_hat now (tracking_error_bound.py, step 1).
2. *Game coordinates.* zeta_r = p_hat - p_ref + tau v_hat, zeta_v = v_hat + tau alpha_hat.
3. *Blend, keeping the guarantee.* With W_u the worst value after holding u for one period
   (tables for u in {u_min, 0, u_max}) and c the invariant level:
   - the smooth controller u_s = -k_p (zeta_r - tau w) - k_d (zeta_v - w) (a critically damped
     PD on the predicted error, w the reference velocity; clipped to the input bounds) is used
     when both tabulated controls around it keep the worst case at or below c; the worst
     value after holding u is quasi-convex in u (convex sublevel sets, linear dynamics), so
     every u in between, u_s included, does too;
   - otherwise the optimal held control argmin_u W_u: for a held input this is the exact form
     of "bang-bang on the sign of dV/dv" (W_u ~ V + D (dV/dr (v - beta) + dV/dv u)).
   Either way W(zeta) <= c at the next sample, so the state never leaves the level set.
   Outside the tables, or where every W_u is at the tables' cap (far off the reference, e.g.
   right after take-off), the clipped smooth controller is used; no guarantee applies there.
4. *Units for cflib.* pitch = atan(u_x / g), roll = -atan(u_y / g) (degrees), thrust PWM =
   mass (u_z + g) * pwm_per_newton, rounded and clipped to [0, pwm_max]; the acceleration
   actually commanded (after rounding) is what step 1 replays next time.

Convention (fixed for the project): ``cf.commander.send_setpoint(roll_deg, pitch_deg, 0.0,
thrust_pwm)`` with vx' = g tan(pitch), vy' = -g tan(roll), vz' = thrust/mass - g, yaw held at 0.

The arithmetic is one numba kernel over a batch of robots: the robot calls it with a batch of
one, the Monte Carlo (closed_loop.py) with thousands of episodes, so both run the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from scaffold_agents.robot.fastrack.params import GRAVITY_MPS2
from scaffold_agents.robot.fastrack.tracking_error_bound import AXIS_GROUP, FastrackSolution

# Diagnostics per axis (out_diag[:, axis, k]).
DIAG_VALUE = 0  # min_u W_u at zeta (the sampled game's value), or inf outside the tables
DIAG_MODE = 1  # 0 smooth, 1 optimal (bang), 2 outside the tables
DIAG_ZETA_R = 2
DIAG_ZETA_V = 3
N_DIAG = 4

MODE_SMOOTH = 0
MODE_OPTIMAL = 1
MODE_OUTSIDE = 2

# Layout of the packed constants.
_C_LAG = 0  # 3 entries
_C_KP = 3  # 2 entries (xy, z)
_C_KD = 5  # 2 entries
_C_MASS = 7
_C_PWM_PER_N = 8
_C_PWM_MAX = 9
_C_G = 10
_C_BLEND = 11  # 1: smooth controller where certified, 0: always the optimal held control
_N_CONST = 12


@dataclass(frozen=True)
class ActuatorMap:
    """From the commanded acceleration to cflib units (the robot type's thrust map)."""

    mass_kg: float
    pwm_per_newton: float
    pwm_max: int

    @classmethod
    def from_robot_type(cls, robot_type) -> "ActuatorMap":
        return cls(float(robot_type.mass_kg), float(robot_type.pwm_per_newton), int(robot_type.pwm_max))

    @property
    def hover_pwm(self) -> int:
        return int(round(self.mass_kg * GRAVITY_MPS2 * self.pwm_per_newton))


@njit(cache=True, inline="always")
def _propagate(p, v, alpha, u, h, lag):
    """Exact state after holding u for h through the first-order lag (no disturbance)."""
    if lag <= 1e-9:
        return p + v * h + 0.5 * u * h * h, v + u * h, u
    e = math.exp(-h / lag)
    gap = alpha - u
    v_new = v + u * h + gap * lag * (1.0 - e)
    p_new = p + v * h + 0.5 * u * h * h + gap * lag * (h - lag * (1.0 - e))
    return p_new, v_new, u + gap * e


# Over 80 lines, on purpose: one compiled kernel called every tracking tick (100 Hz) and by the Monte Carlo over
# thousands of episodes. Split into inlined stages (predict, blend, units, history) it gave the same outputs but
# ran 1.2x (batch 1) to 1.5x (batch 2000) slower (issue 19, measured A/B in one process), so it stays one loop.
@njit(cache=True)
def control_kernel(  # noqa: C901 (see above)
    state_in,  # (N, 4, 3): position, velocity, reference position, reference velocity
    now,  # time of this call (s)
    pose_age,  # age of position/velocity (s)
    tables,  # (2, n_u, n_r, n_v): W_u per group
    grid,  # (2, 4): r_min, dr, v_min, dv per group
    controls,  # (2, n_u) ascending
    level,  # (2,)
    cap,  # (2,): table values are capped here; at the cap the tables carry no information
    consts,  # (_N_CONST,)
    hist_t,  # (K,) command start times, most recent first
    hist_u,  # (N, K, 3) commanded accelerations
    hist_alpha,  # (N, K, 3) modelled actual acceleration at each command's start
    out_cmd,  # (N, 3): roll_deg, pitch_deg, thrust_pwm
    out_diag,  # (N, 3, N_DIAG)
):
    n_batch = state_in.shape[0]
    depth = hist_t.shape[0]
    n_u = controls.shape[1]
    n_r = tables.shape[2]
    n_v = tables.shape[3]
    t_pose = now - pose_age
    # Oldest command in effect at the pose time (all robots share the clock).
    first = depth - 1
    for k in range(depth):
        if hist_t[k] <= t_pose:
            first = k
            break
    g = consts[_C_G]
    mass = consts[_C_MASS]
    pwm_per_n = consts[_C_PWM_PER_N]
    pwm_max = consts[_C_PWM_MAX]
    applied = np.empty(3)
    alpha_now = np.empty(3)
    for n in range(n_batch):
        for axis in range(3):
            grp = 0 if axis < 2 else 1
            lag = consts[_C_LAG + axis]
            # 1. Predict the present from the pose and the commands since.
            u0 = hist_u[n, first, axis]
            dt0 = t_pose - hist_t[first]
            if dt0 < 0.0:
                dt0 = 0.0  # pose older than the history: assume the oldest command held
            if lag <= 1e-9:
                alpha = u0
            else:
                alpha = u0 + (hist_alpha[n, first, axis] - u0) * math.exp(-dt0 / lag)
            p = state_in[n, 0, axis]
            v = state_in[n, 1, axis]
            t = t_pose
            for j in range(first, -1, -1):
                end = now if j == 0 else hist_t[j - 1]
                h = end - t
                if h > 0.0:
                    p, v, alpha = _propagate(p, v, alpha, hist_u[n, j, axis], h, lag)
                    t = end
            alpha_now[axis] = alpha
            # 2. Game coordinates.
            w = state_in[n, 3, axis]
            zeta_r = p - state_in[n, 2, axis] + lag * v
            zeta_v = v + lag * alpha
            u_lo = controls[grp, 0]
            u_hi = controls[grp, n_u - 1]
            u_s = -consts[_C_KP + grp] * (zeta_r - lag * w) - consts[_C_KD + grp] * (zeta_v - w)
            u_s = min(max(u_s, u_lo), u_hi)
            # 3. Blend.
            fi = (zeta_r - grid[grp, 0]) / grid[grp, 1]
            fj = (zeta_v - grid[grp, 2]) / grid[grp, 3]
            out_diag[n, axis, DIAG_ZETA_R] = zeta_r
            out_diag[n, axis, DIAG_ZETA_V] = zeta_v
            if fi < 0.0 or fj < 0.0 or fi > n_r - 1 or fj > n_v - 1:
                u = u_s
                out_diag[n, axis, DIAG_VALUE] = np.inf
                out_diag[n, axis, DIAG_MODE] = MODE_OUTSIDE
            else:
                i0 = min(int(fi), n_r - 2)
                j0 = min(int(fj), n_v - 2)
                wi = fi - i0
                wj = fj - j0
                c00 = (1.0 - wi) * (1.0 - wj)
                c10 = wi * (1.0 - wj)
                c01 = (1.0 - wi) * wj
                c11 = wi * wj
                best = 0
                best_value = np.inf
                bracket = 0
                for m in range(n_u - 1):
                    if controls[grp, m + 1] >= u_s:
                        bracket = m
                        break
                worst_bracket = -np.inf
                for m in range(n_u):
                    value = (
                        c00 * tables[grp, m, i0, j0]
                        + c10 * tables[grp, m, i0 + 1, j0]
                        + c01 * tables[grp, m, i0, j0 + 1]
                        + c11 * tables[grp, m, i0 + 1, j0 + 1]
                    )
                    if value < best_value:
                        best_value = value
                        best = m
                    if m == bracket or m == bracket + 1:
                        worst_bracket = max(worst_bracket, value)
                out_diag[n, axis, DIAG_VALUE] = best_value
                if best_value >= cap[grp]:
                    u = u_s
                    out_diag[n, axis, DIAG_MODE] = MODE_OUTSIDE
                elif consts[_C_BLEND] > 0.5 and worst_bracket <= level[grp]:
                    u = u_s
                    out_diag[n, axis, DIAG_MODE] = MODE_SMOOTH
                else:
                    u = controls[grp, best]
                    out_diag[n, axis, DIAG_MODE] = MODE_OPTIMAL
            # 4. Units; remember the acceleration actually commanded.
            if axis == 0:
                pitch = math.atan(u / g)
                out_cmd[n, 1] = math.degrees(pitch)
                applied[axis] = g * math.tan(pitch)
            elif axis == 1:
                roll = -math.atan(u / g)
                out_cmd[n, 0] = math.degrees(roll)
                applied[axis] = -g * math.tan(roll)
            else:
                # Round to the nearest PWM step that stays inside [u_lo, u_hi] (and the PWM range):
                # the game never sees more authority than it was given.
                pwm = float(round(mass * (u + g) * pwm_per_n))
                pwm = min(max(pwm, math.ceil(mass * (u_lo + g) * pwm_per_n - 1e-9)),
                          math.floor(mass * (u_hi + g) * pwm_per_n + 1e-9))
                pwm = min(max(pwm, 0.0), pwm_max)
                out_cmd[n, 2] = pwm
                applied[axis] = pwm / pwm_per_n / mass - g
        for k in range(depth - 1, 0, -1):
            for axis in range(3):
                hist_u[n, k, axis] = hist_u[n, k - 1, axis]
                hist_alpha[n, k, axis] = hist_alpha[n, k - 1, axis]
        for axis in range(3):
            hist_u[n, 0, axis] = applied[axis]
            hist_alpha[n, 0, axis] = alpha_now[axis]
    for k in range(depth - 1, 0, -1):
        hist_t[k] = hist_t[k - 1]
    hist_t[0] = now


class BatchTrackingController:
    """The controller for N robots (or Monte Carlo episodes) that share one clock."""

    def __init__(
        self,
        solution: FastrackSolution,
        actuator: ActuatorMap,
        batch: int = 1,
        natural_frequency_rad_s: tuple[float, float] = (5.0, 5.0),
        blend: bool = True,
        history_s: float = 0.25,
    ) -> None:
        params = solution.params
        self.solution = solution
        self.actuator = actuator
        self.batch = batch
        self.period_s = 1.0 / params.control_rate_hz
        self.calls_per_decision = params.calls_per_decision
        self.max_pose_age_s = params.pose_latency_s
        xy, z = solution.axes
        if xy.hold_values.shape[1:] != z.hold_values.shape[1:] or len(xy.controls) != len(z.controls):
            raise ValueError("the xy and z tables must have the same shape")
        self._tables = np.ascontiguousarray(np.stack([xy.hold_values, z.hold_values]))
        self._grid = np.array([[a.grid.r_min, a.grid.dr, a.grid.v_min, a.grid.dv] for a in (xy, z)])
        self._controls = np.ascontiguousarray(np.stack([xy.controls, z.controls]))
        self._level = np.array([xy.level, z.level])
        self._cap = np.array([xy.value_cap, z.value_cap]) * (1.0 - 1e-9)
        consts = np.zeros(_N_CONST)
        consts[_C_LAG : _C_LAG + 3] = [solution.axes[g].game.lag_s for g in AXIS_GROUP]
        for g, omega in enumerate(natural_frequency_rad_s):
            consts[_C_KP + g] = omega * omega
            consts[_C_KD + g] = 2.0 * omega
        consts[_C_MASS] = actuator.mass_kg
        consts[_C_PWM_PER_N] = actuator.pwm_per_newton
        consts[_C_PWM_MAX] = actuator.pwm_max
        consts[_C_G] = GRAVITY_MPS2
        consts[_C_BLEND] = 1.0 if blend else 0.0
        self._consts = consts
        # Enough remembered commands to replay a pose up to ``history_s`` old: a pose older
        # than the configured latency only keeps its bound grown by robot/fastrack/latency.py
        # if the whole age is replayed, so the robot sizes this to the oldest pose it accepts.
        self.history_depth = int(math.ceil(max(self.max_pose_age_s, history_s) / params.hold_s)) + 2
        self.state_in = np.zeros((batch, 4, 3))
        self.out_cmd = np.zeros((batch, 3))
        self.out_diag = np.zeros((batch, 3, N_DIAG))
        self._hist_t = np.zeros(self.history_depth)
        self._hist_u = np.zeros((batch, self.history_depth, 3))
        self._hist_alpha = np.zeros((batch, self.history_depth, 3))
        self.reset()
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load the cached compilation of) the kernel now, not in the first
        tracking-loop call: that takes a second or two the very first time."""
        scratch = BatchTrackingController.__new__(BatchTrackingController)
        scratch.__dict__.update(self.__dict__)
        scratch.state_in = np.zeros((1, 4, 3))
        scratch.out_cmd = np.zeros((1, 3))
        scratch.out_diag = np.zeros((1, 3, N_DIAG))
        scratch._hist_t = self._hist_t.copy()
        scratch._hist_u = self._hist_u[:1].copy()
        scratch._hist_alpha = self._hist_alpha[:1].copy()
        scratch._calls = 0
        scratch.step(now_s=0.0)

    def reset(self, now_s: float | None = None, acceleration_mps2: np.ndarray | None = None) -> None:
        """Forget the command history: assume ``acceleration_mps2`` (default 0: hover) was
        commanded, and reached, for as long as the history reaches back."""
        accel = (np.zeros((self.batch, 3)) if acceleration_mps2 is None
                 else np.broadcast_to(acceleration_mps2, (self.batch, 3)))
        self._hist_u[:] = accel[:, None, :]
        self._hist_alpha[:] = accel[:, None, :]
        self._hist_t[:] = -np.inf
        self._now = None if now_s is None else float(now_s)
        self._calls = 0

    def step(self, now_s: float | None = None, pose_age_s: float | None = None) -> None:
        """Run the kernel on ``self.state_in``; results in ``out_cmd`` and ``out_diag``."""
        if now_s is not None:
            now = float(now_s)
        else:
            now = 0.0 if self._now is None else self._now + self.period_s
        age = self.max_pose_age_s if pose_age_s is None else max(0.0, float(pose_age_s))
        decide = self._calls % self.calls_per_decision == 0
        self._calls += 1
        if not decide:
            # Between decisions the command (and so the command history) carries on unchanged.
            self._now = now
            return
        control_kernel(
            self.state_in,
            now,
            age,
            self._tables,
            self._grid,
            self._controls,
            self._level,
            self._cap,
            self._consts,
            self._hist_t,
            self._hist_u,
            self._hist_alpha,
            self.out_cmd,
            self.out_diag,
        )
        self._now = now


class TrackingController:
    """One robot's controller. Call ``control`` once per control period.

    ``control(position, velocity, ref_position, ref_velocity) -> (roll_deg, pitch_deg, thrust_pwm)``,
    world frame, metres and m/s. ``position``/``velocity`` are the latest pose (``pose_age_s``
    old, default the configured worst case); ``ref_*`` the plan at "now". ``now_s`` (any clock,
    seconds) lets the controller use real call times; without it calls are taken to be exactly
    one control period apart. Stateful: it remembers its recent commands, so if the robot sent
    something else in between (take-off, another mode), call ``reset()`` before resuming.
    """

    def __init__(self, solution: FastrackSolution, actuator: ActuatorMap,
                 natural_frequency_rad_s: tuple[float, float] = (5.0, 5.0), history_s: float = 0.25) -> None:
        self._batch = BatchTrackingController(solution, actuator, 1, natural_frequency_rad_s, history_s=history_s)
        self._state = self._batch.state_in[0]
        self._cmd = self._batch.out_cmd[0]
        self._diag = self._batch.out_diag[0]
        self.solution = solution

    def reset(self, now_s: float | None = None) -> None:
        self._batch.reset(now_s)

    def control(self, position, velocity, ref_position, ref_velocity, pose_age_s: float | None = None,
                now_s: float | None = None) -> tuple[float, float, int]:
        s = self._state
        s[0, 0], s[0, 1], s[0, 2] = position
        s[1, 0], s[1, 1], s[1, 2] = velocity
        s[2, 0], s[2, 1], s[2, 2] = ref_position
        s[3, 0], s[3, 1], s[3, 2] = ref_velocity
        self._batch.step(now_s, pose_age_s)
        c = self._cmd
        return float(c[0]), float(c[1]), int(c[2])

    @property
    def last_modes(self) -> tuple[int, int, int]:
        """Per axis: 0 smooth, 1 optimal (bang-bang), 2 outside the tables."""
        x, y, z = (int(m) for m in self._diag[:, DIAG_MODE])
        return x, y, z

    @property
    def last_values(self) -> np.ndarray:
        """Per axis: the sampled game's value at the predicted state (compare with ``levels``)."""
        return self._diag[:, DIAG_VALUE].copy()

    @property
    def levels(self) -> np.ndarray:
        return np.array([self.solution.axis(i).level for i in range(3)])
