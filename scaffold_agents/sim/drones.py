"""Every drone's numeric state in arrays, and the fleet-wide loops that step it.

The per-drone firmware emulations (``firmware.Crazyflie``) write their
effective setpoints into ``setpoints`` and read the estimate and the truth
from here; the loops run over the whole fleet at once:

* :meth:`Drones.position_loop` - the onboard position controllers (100 Hz),
* :meth:`Drones.physics_steps` - per physics step, the attitude loop's
  command, the physics, and the IMU sum the estimator integrates,
* :meth:`Drones.estimator_step` - the estimators' prediction with the IMU
  acceleration averaged since the last call,
* :meth:`Drones.sample_gusts` - the wind at a time (held between calls).

Time and time steps are arguments; nothing reads a clock.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from scaffold_agents.sim import physics
from scaffold_agents.sim.controller import PositionController, attitude_command
from scaffold_agents.sim.estimator import PositionEstimator
from scaffold_agents.sim.physics import Gusts, QuadParams, QuadState, step_drone
from scaffold_agents.sim.setpoint import SetpointTable

# White noise on each accelerometer sample the estimator integrates (m/s^2).
IMU_NOISE_STD = 0.02


# numba's on-disk cache checks only this file's timestamp, not the kernels it calls
# (physics.step_drone, controller.attitude_command): after changing one of those,
# touch this file too, or a warm cache keeps running the old compiled physics.
@njit(cache=True)
def _run_physics_steps(
    steps, dt,
    mode_xy, mode_z, mode_attitude, sp_attitude, sp_rate, sp_thrust,
    attitude_desired, thrust_desired, rate_attitude,
    position, velocity, acceleration, attitude, attitude_rate, position_rate, thrust_n, on_ground,
    mass, pwm_per_newton, pwm_max, gain, d_v, d_a, floor_z,
    attitude_command_out, thrust_command_out, imu_sum,
):  # pragma: no cover - compiled
    n = position.shape[0]
    command = np.zeros(2)
    for _ in range(steps):
        for i in range(n):
            thrust = attitude_command(
                i, mode_xy, mode_z, mode_attitude, sp_attitude, sp_rate, sp_thrust,
                attitude_desired, thrust_desired, rate_attitude, dt, command,
            )
            thrust = min(max(thrust, 0.0), pwm_max[i])
            attitude_command_out[i, 0] = command[0]
            attitude_command_out[i, 1] = command[1]
            thrust_command_out[i] = thrust
            step_drone(
                i, position, velocity, acceleration, attitude, attitude_rate, position_rate, thrust_n, on_ground,
                command[0], command[1], thrust, mass, pwm_per_newton, pwm_max, gain, d_v, d_a, floor_z, dt,
            )
            for axis in range(3):
                imu_sum[i, axis] += acceleration[i, axis] * dt


class Drones:
    def __init__(self, params: QuadParams, starts: np.ndarray, gusts: Gusts, rng: np.random.Generator) -> None:
        starts = np.asarray(starts, dtype=float)
        self.n = starts.shape[0]
        self.params = params
        self.truth = QuadState(starts)
        self.estimator = PositionEstimator(starts)
        self.setpoints = SetpointTable(self.n)
        self.controller = PositionController(params)
        self.gusts = gusts
        self.rng = rng
        self.attitude_command = np.zeros((self.n, 2))
        self.thrust_command = np.zeros(self.n)  # pwm applied in the last physics step
        self.d_v = np.zeros((self.n, 3))
        self.d_a = np.zeros((self.n, 3))
        self._imu_sum = np.zeros((self.n, 3))
        self._imu_time = 0.0
        self._gain_dt = -1.0
        self._gain = np.ones(self.n)

    def position_loop(self, dt: float) -> None:
        self.controller.update(self.setpoints, self.estimator.position, self.estimator.velocity, dt)
        self.setpoints.position_loop_stale = False

    def sample_gusts(self, t: float) -> None:
        self.d_v[:], self.d_a[:] = self.gusts.sample(t)

    def physics_steps(self, dt: float, steps: int = 1) -> None:
        """Advance the truth by ``steps`` physics steps of ``dt`` under the current setpoints and gusts."""
        if dt != self._gain_dt:
            self._gain = physics.lag_gain(self.params.attitude_tau_s, dt)
            self._gain_dt = dt
        if self.setpoints.position_loop_stale:
            # Entered position control since the last loop step: compute its output now, no integration.
            self.position_loop(0.0)
        sp, c, s, p = self.setpoints, self.controller, self.truth, self.params
        _run_physics_steps(
            steps, dt,
            sp.mode_xy, sp.mode_z, sp.mode_attitude, sp.attitude, sp.attitude_rate, sp.thrust_pwm,
            c.attitude_desired, c.thrust_desired, c.rate_attitude,
            s.position, s.velocity, s.acceleration, s.attitude, s.attitude_rate, s.position_rate, s.thrust_n,
            s.on_ground,
            p.mass_kg, p.pwm_per_newton, p.pwm_max, self._gain, self.d_v, self.d_a, p.floor_z,
            self.attitude_command, self.thrust_command, self._imu_sum,
        )
        self._imu_time += dt * steps

    def estimator_step(self) -> None:
        if self._imu_time <= 0.0:
            return
        dt = self._imu_time
        mean = self._imu_sum / dt
        mean += self.rng.normal(0.0, IMU_NOISE_STD, size=mean.shape)
        self.estimator.predict(mean, dt)
        self._imu_sum[:] = 0.0
        self._imu_time = 0.0
