"""The onboard position estimator of every emulated Crazyflie, vectorized.

Per drone and axis, a two-state Kalman filter on s = (p, v), driven by the
IMU's acceleration and corrected by external position (``send_extpos`` /
``send_extpose``), which is how the firmware's Kalman filter uses mocap:

    predict:  p += v dt + a dt^2 / 2,   v += a dt
              P = F P F^T + q G G^T,    F = [[1, dt], [0, 1]],  G = [dt^2/2, dt]
    update:   K = P H^T / (H P H^T + r^2),  H = [1, 0],  s += K (z - p)

with q the acceleration process-noise variance (firmware defaults 0.5 m/s^2
std horizontally, 1.0 vertically) and r the measurement std
(``locSrv.extPosStdDev``). ``kalman.varPX/varPY/varPZ`` are P[0, 0]: they
settle only while positions keep arriving, which is what
``cflib.utils.reset_estimator`` waits for. Without external positions the
estimate dead-reckons from the IMU and its variance grows without bound.
"""

from __future__ import annotations

import numpy as np

PROCESS_NOISE_ACC = np.array([0.5, 0.5, 1.0])
INITIAL_STD_POSITION = np.array([100.0, 100.0, 1.0])
INITIAL_STD_VELOCITY = 0.01


class PositionEstimator:
    def __init__(self, positions: np.ndarray) -> None:
        positions = np.asarray(positions, dtype=float)
        n = positions.shape[0]
        self.position = positions.copy()
        self.velocity = np.zeros((n, 3))
        self.acceleration = np.zeros((n, 3))
        self.p00 = np.empty((n, 3))
        self.p01 = np.zeros((n, 3))
        self.p11 = np.empty((n, 3))
        self._q = PROCESS_NOISE_ACC**2
        for i in range(n):
            self.reset(i, positions[i])

    def reset(self, i: int, position: np.ndarray) -> None:
        """Start drone ``i`` over at ``position`` with the firmware's initial uncertainty."""
        self.position[i] = position
        self.velocity[i] = 0.0
        self.acceleration[i] = 0.0
        self.p00[i] = INITIAL_STD_POSITION**2
        self.p01[i] = 0.0
        self.p11[i] = INITIAL_STD_VELOCITY**2

    def predict(self, acceleration: np.ndarray, dt: float) -> None:
        """Propagate every drone by ``dt`` with the measured accelerations (N, 3)."""
        a = acceleration
        self.acceleration[:] = a
        self.position += self.velocity * dt + 0.5 * dt * dt * a
        self.velocity += a * dt
        q = self._q
        p00, p01, p11 = self.p00, self.p01, self.p11
        p00 += dt * (2.0 * p01 + dt * p11) + q * (0.25 * dt**4)
        p01 += dt * p11 + q * (0.5 * dt**3)
        p11 += q * (dt * dt)

    def update_position(self, i: int, measured: np.ndarray, std_m: float) -> None:
        """Fuse one external position measurement (3,) of drone ``i``."""
        r2 = max(float(std_m), 1e-6) ** 2
        p00, p01 = self.p00[i], self.p01[i]
        s = p00 + r2
        k0 = p00 / s
        k1 = p01 / s
        innovation = np.asarray(measured, dtype=float) - self.position[i]
        self.position[i] += k0 * innovation
        self.velocity[i] += k1 * innovation
        self.p11[i] -= k1 * p01
        self.p01[i] = (1.0 - k0) * p01
        self.p00[i] = (1.0 - k0) * p00
