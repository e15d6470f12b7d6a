"""The simulated lab without its sockets: drones, firmware, wind and humans, stepped in time.

:meth:`SimCore.advance` runs the simulation up to a given time in fixed
physics steps (``Sim.physics_rate_hz``, rounded so that a whole number of
steps make up the 10 ms control period). At every 10 ms boundary it runs
what a Crazyflie runs at 100 Hz, in the firmware's order: the estimator's
prediction with the IMU, then each drone's commander, high-level commander
and supervisor, then the position controllers. Humans step at
``HUMAN_RATE_HZ``. Samplers (mocap, ground truth) are called at their own
rates with the time of the physics step they fall on.

Everything takes time as an argument, so the real-time lab
(:mod:`scaffold_agents.sim.lab`) and a faster-than-real-time harness drive
the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from scaffold_agents.runtime.config import Fleet, Robot
from scaffold_agents.sim.battery import Battery
from scaffold_agents.sim.drones import Drones
from scaffold_agents.sim.firmware import CONTROL_RATE_HZ, Crazyflie
from scaffold_agents.sim.physics import Gusts, QuadParams

HUMAN_RATE_HZ = 50.0


class CrowdLike(Protocol):
    """What the lab needs from the crowd simulator (``scaffold_agents.sim.humans.Crowd``)."""

    ids: list[str]
    positions: np.ndarray  # (H, 2) or (H, 3)
    velocities: np.ndarray

    def step(self, dt: float, robot_positions: np.ndarray) -> Any: ...


@dataclass
class _Sampler:
    period_s: float
    callback: Callable[[float], None]
    next_time: float


class SimCore:
    def __init__(self, fleet: Fleet, t0: float, crowd: CrowdLike | None = None,
                 robots: list[Robot] | None = None) -> None:
        """Simulate ``robots`` (default: every robot of the fleet) and ``crowd`` from time t0."""
        self.fleet = fleet
        robots = list(fleet.robots) if robots is None else robots
        self.robots = robots
        seeds = np.random.SeedSequence(fleet.sim.seed).spawn(3)
        self.rng_gusts = np.random.default_rng(seeds[0])
        self.rng_sensors = np.random.default_rng(seeds[1])
        self.rng_mocap = np.random.default_rng(seeds[2])
        self.params = QuadParams.from_fleet(fleet, robots)
        starts = np.array([robot.start for robot in robots], dtype=float).reshape(-1, 3)
        starts[:, 2] = np.maximum(starts[:, 2], self.params.floor_z)
        gusts = Gusts(
            self.params.disturbance_velocity_mps,
            self.params.disturbance_accel_mps2,
            fleet.sim.gust_period_s,
            self.rng_gusts,
            t0,
        )
        self.drones = Drones(self.params, starts, gusts, self.rng_sensors)
        self.firmwares = [
            Crazyflie(i, self.drones, Battery(fleet.sim.battery_drain_per_s), t0) for i in range(len(robots))
        ]
        self.robot_ids = [robot.id for robot in robots]
        self.substeps = max(1, round(fleet.sim.physics_rate_hz / CONTROL_RATE_HZ))
        self.control_dt = 1.0 / CONTROL_RATE_HZ
        self.physics_dt = self.control_dt / self.substeps
        self.t0 = t0
        self._steps = 0
        self.t = t0
        self._ticked_step = -1
        self.crowd = crowd
        self._human_every = max(1, round(CONTROL_RATE_HZ / HUMAN_RATE_HZ))
        self.human_time = t0
        self._samplers: list[_Sampler] = []
        # Load the compiled kernels now, not when the first client's packet arrives.
        self.drones.physics_steps(self.physics_dt, 0)
        self.advance(t0)

    # -- time --------------------------------------------------------------
    @property
    def next_tick_time(self) -> float:
        """The time of the next control tick that has not run yet."""
        k = self._steps
        pending = k if (k % self.substeps == 0 and self._ticked_step != k) else (k // self.substeps + 1) * self.substeps
        return self.t0 + pending * self.physics_dt

    def add_sampler(self, rate_hz: float, callback: Callable[[float], None]) -> None:
        """Call ``callback(t)`` every 1/rate_hz seconds of simulated time, at physics-step times."""
        period = 1.0 / rate_hz
        self._samplers.append(_Sampler(period, callback, self.t))

    def advance(self, t_target: float) -> int:
        """Run the simulation up to ``t_target``; returns the number of physics steps taken."""
        taken = 0
        dt = self.physics_dt
        while True:
            k = self._steps
            if k % self.substeps == 0 and self._ticked_step != k:
                self._control_tick(self.t)
                self._ticked_step = k
            steps = math.floor((t_target + 1e-9 - self.t0) / dt) - k
            if steps <= 0:
                break
            steps = min(steps, self.substeps - k % self.substeps)
            for sampler in self._samplers:
                until = math.ceil((sampler.next_time - 1e-9 - self.t) / dt)
                steps = min(steps, max(1, until))
            self.drones.physics_steps(dt, steps)
            self._steps = k + steps
            self.t = self.t0 + self._steps * dt
            taken += steps
            for sampler in self._samplers:
                if self.t + 1e-9 >= sampler.next_time:
                    sampler.callback(self.t)
                    sampler.next_time += sampler.period_s
                    if sampler.next_time <= self.t:
                        sampler.next_time = self.t + sampler.period_s
        return taken

    def _control_tick(self, t: float) -> None:
        d = self.drones
        d.sample_gusts(t)
        d.estimator_step()
        for firmware in self.firmwares:
            firmware.tick(t)
        d.position_loop(self.control_dt)
        if self.crowd is not None:
            tick_index = self._steps // self.substeps
            if tick_index % self._human_every == 0 and t > self.human_time:
                self.crowd.step(t - self.human_time, d.truth.position.copy())
                self.human_time = t

    # -- what the outside sees -----------------------------------------------
    def human_positions(self, t: float) -> np.ndarray:
        """(H, 3) human positions at t, extrapolated from their last step (z = floor)."""
        if self.crowd is None:
            return np.zeros((0, 3))
        pos = np.asarray(self.crowd.positions, dtype=float)
        vel = np.asarray(self.crowd.velocities, dtype=float)
        out = np.zeros((pos.shape[0], 3))
        out[:, :2] = pos[:, :2] + vel[:, :2] * max(0.0, t - self.human_time)
        out[:, 2] = self.params.floor_z
        return out

    def human_velocities(self) -> np.ndarray:
        if self.crowd is None:
            return np.zeros((0, 3))
        vel = np.asarray(self.crowd.velocities, dtype=float)
        out = np.zeros((vel.shape[0], 3))
        out[:, :2] = vel[:, :2]
        return out

    @property
    def human_ids(self) -> list[str]:
        return list(self.crowd.ids) if self.crowd is not None else []

    def firmware(self, robot_id: str) -> Crazyflie:
        return self.firmwares[self.robot_ids.index(robot_id)]
