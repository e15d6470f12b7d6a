"""Time-stamped reference trajectories: the planner's output and every peer's plan.

A trajectory is a list of states ``(t_i, p_i, v_i)`` in absolute time (Unix
seconds). Between samples the position is the straight line

    p(t) = p_i + (t - t_i) / (t_{i+1} - t_i) * (p_{i+1} - p_i),    t_i <= t <= t_{i+1},

so ``v_i`` is the constant velocity of segment ``i`` and the last velocity is 0:
after its last sample a trajectory *holds* its last position forever (the
hover tail). Before its first sample it is at its first position. Every reader
(the robot's tracker, every peer's planner, the checker) interprets a plan
this way; the wire carries ``times``, ``positions`` and ``velocities`` as is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=np.float64, copy=True)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Piecewise-linear positions in absolute time; ``velocities[i]`` is segment ``i``'s velocity."""

    times: np.ndarray  # (N,) strictly increasing, absolute seconds
    positions: np.ndarray  # (N, 3) metres
    velocities: np.ndarray  # (N, 3) m/s; the last row is the hover (0)

    def __post_init__(self) -> None:
        times = _readonly(self.times).reshape(-1)
        positions = _readonly(self.positions)
        velocities = _readonly(self.velocities)
        n = times.shape[0]
        if n < 1:
            raise ValueError("a trajectory needs at least one state")
        if positions.shape != (n, 3) or velocities.shape != (n, 3):
            raise ValueError(f"positions and velocities must have shape ({n}, 3), "
                             f"got {positions.shape} and {velocities.shape}")
        if not (np.isfinite(times).all() and np.isfinite(positions).all() and np.isfinite(velocities).all()):
            raise ValueError("trajectory values must be finite")
        if n > 1 and not np.all(np.diff(times) > 0):
            raise ValueError("trajectory times must be strictly increasing")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "velocities", velocities)

    # -- construction -----------------------------------------------------------------

    @classmethod
    def from_waypoints(cls, times: ArrayLike, positions: ArrayLike) -> "Trajectory":
        """Straight segments between waypoints; velocities follow, the last one is 0."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        velocities = np.zeros_like(positions)
        if times.shape[0] > 1 and np.all(np.diff(times) > 0):  # otherwise __post_init__ says why
            velocities[:-1] = np.diff(positions, axis=0) / np.diff(times)[:, None]
        return cls(times, positions, velocities)

    @classmethod
    def hover(cls, t: float, position: np.ndarray) -> "Trajectory":
        """Holding ``position`` from ``t`` on."""
        return cls.from_waypoints(np.array([t]), np.asarray(position, dtype=np.float64).reshape(1, 3))

    # -- queries ------------------------------------------------------------------------

    @property
    def start_time(self) -> float:
        return float(self.times[0])

    @property
    def end_time(self) -> float:
        return float(self.times[-1])

    @property
    def final_position(self) -> np.ndarray:
        return self.positions[-1].copy()

    def __len__(self) -> int:
        return int(self.times.shape[0])

    def position_at(self, t: float | np.ndarray) -> np.ndarray:
        """Position(s) at absolute time(s) ``t``: shape (3,) for a scalar, (M, 3) for an array."""
        tt = np.asarray(t, dtype=np.float64)
        flat = tt.reshape(-1)
        out = np.empty((flat.shape[0], 3))
        for axis in range(3):
            out[:, axis] = np.interp(flat, self.times, self.positions[:, axis])
        return out[0] if tt.ndim == 0 else out.reshape(tt.shape + (3,))

    def velocity_at(self, t: float | np.ndarray) -> np.ndarray:
        """Segment velocity at ``t`` (0 before the start and in the hover tail)."""
        tt = np.asarray(t, dtype=np.float64)
        flat = tt.reshape(-1)
        index = np.searchsorted(self.times, flat, side="right") - 1
        inside = (index >= 0) & (index < len(self) - 1)
        out = np.zeros((flat.shape[0], 3))
        out[inside] = self.velocities[index[inside]]
        return out[0] if tt.ndim == 0 else out.reshape(tt.shape + (3,))

    def max_axis_speed(self) -> float:
        """The largest per-axis speed of any segment, from positions (not the stated velocities)."""
        if len(self) < 2:
            return 0.0
        speeds = np.abs(np.diff(self.positions, axis=0)) / np.diff(self.times)[:, None]
        return float(speeds.max())

    # -- editing ------------------------------------------------------------------------

    def between(self, t0: float, t1: float) -> "Trajectory":
        """The states on ``[t0, t1]`` (interpolated at both ends, every breakpoint inside kept)."""
        if not t1 >= t0:
            raise ValueError(f"between({t0}, {t1}): t1 must not be before t0")
        inner = self.times[(self.times > t0) & (self.times < t1)]
        if t1 - t0 > 1e-9:
            times = np.concatenate(([t0], inner, [t1]))
        else:
            times = np.array([t0])
        return Trajectory.from_waypoints(times, self.position_at(times))

    def then(self, other: "Trajectory") -> "Trajectory":
        """This trajectory followed by ``other``, which starts where and when (or after) this one ends."""
        gap = other.times[0] - self.times[-1]
        if gap < -1e-9:
            raise ValueError("the second trajectory starts before the first one ends")
        if not np.allclose(other.positions[0], self.positions[-1], atol=1e-6):
            raise ValueError("the second trajectory does not start where the first one ends")
        if gap <= 1e-9:
            times = np.concatenate((self.times, other.times[1:]))
            positions = np.concatenate((self.positions, other.positions[1:]))
        else:  # hold in between
            times = np.concatenate((self.times, other.times))
            positions = np.concatenate((self.positions, other.positions))
        return Trajectory.from_waypoints(times, positions)

    def simplified(self, tolerance: float = 1e-9) -> "Trajectory":
        """Drop samples inside straight constant-velocity runs; the path is unchanged."""
        if len(self) <= 2:
            return self
        v = np.diff(self.positions, axis=0) / np.diff(self.times)[:, None]
        keep = np.ones(len(self), dtype=bool)
        keep[1:-1] = np.abs(v[1:] - v[:-1]).max(axis=1) > tolerance
        return Trajectory.from_waypoints(self.times[keep], self.positions[keep])
