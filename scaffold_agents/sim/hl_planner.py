"""The high-level commander's planner: takeoff, land, go_to and uploaded trajectories.

As in the firmware (``planner.c``, ``pptraj.c``), a trajectory is a list of
pieces, each a polynomial of degree 7 per axis (x, y, z, yaw) in the piece's
local time tau in seconds:

    p(tau) = sum_k c_k tau^k,   k = 0..7

Takeoff, land and go_to plan one piece: the unique degree-7 polynomial with
the start position, velocity and acceleration, zero start jerk, and the goal
with zero velocity, acceleration and jerk ("7th order, no jerk"). In
normalized time s = tau / T, with c0 = p0, c1 = v0 T, c2 = a0 T^2 / 2,
c3 = 0, the four end conditions d^j/ds^j p(1) = (p1, 0, 0, 0) are a fixed
4x4 linear system for c4..c7. A linear go_to is the degree-1 piece.

Past its end a trajectory holds its final position with zero velocity and
acceleration. ``timescale`` > 1 slows a trajectory down; ``reversed`` runs
it backwards; ``relative`` shifts it so that it starts where the drone is.

States follow the firmware: IDLE (stopped: motors off), FLYING, LANDING
(back to IDLE when the landing piece ends), DISABLED (a streaming setpoint
took over; the planner produces nothing until told to go_to or land).
Takeoff is accepted only in IDLE, land in any state but LANDING.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

DEGREE = 7
_POWERS = np.arange(DEGREE + 1)
POLY4D_FORMAT = "<" + "8f" * 4 + "f"
POLY4D_SIZE = struct.calcsize(POLY4D_FORMAT)  # 132 bytes


class PlannerState(IntEnum):
    IDLE = 0
    FLYING = 1
    LANDING = 3
    DISABLED = 4


def _end_condition_matrix() -> np.ndarray:
    # Row j: d^j/ds^j of s^k at s = 1, for k = 4..7.
    rows = []
    for j in range(4):
        rows.append([math.perm(k, j) for k in range(4, 8)])
    return np.array(rows, dtype=float)


_END_INVERSE = np.linalg.inv(_end_condition_matrix())
_START_TERMS = np.array([[math.perm(k, j) for k in range(4)] for j in range(4)], dtype=float)


def seventh_order_no_jerk(
    p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray, duration: float
) -> np.ndarray:
    """Time-domain coefficients (axes, 8) from (p0, v0, a0, jerk 0) to (p1, 0, 0, 0) in ``duration`` s."""
    p0, v0, a0, p1 = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (p0, v0, a0, p1))
    T = float(duration)
    low = np.stack([p0, v0 * T, a0 * T * T / 2.0, np.zeros_like(p0)], axis=1)  # (axes, 4) normalized c0..c3
    target = np.stack([p1, np.zeros_like(p1), np.zeros_like(p1), np.zeros_like(p1)], axis=1)
    rhs = target - low @ _START_TERMS.T
    high = rhs @ _END_INVERSE.T
    normalized = np.concatenate([low, high], axis=1)
    return normalized / T ** _POWERS


def linear(p0: np.ndarray, p1: np.ndarray, duration: float) -> np.ndarray:
    """Coefficients (axes, 8) of constant-velocity motion from p0 to p1."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    coefficients = np.zeros((p0.size, DEGREE + 1))
    coefficients[:, 0] = p0
    coefficients[:, 1] = (p1 - p0) / float(duration)
    return coefficients


@dataclass
class Piece:
    duration: float
    coefficients: np.ndarray  # (4, 8): x, y, z, yaw


@njit(cache=True)
def _evaluate(coefficients: np.ndarray, tau: float) -> np.ndarray:  # pragma: no cover - compiled
    out = np.zeros((3, coefficients.shape[0]))
    for axis in range(coefficients.shape[0]):
        p = v = a = 0.0
        for k in range(DEGREE, -1, -1):  # Horner, with the derivatives alongside
            a = a * tau + 2.0 * v
            v = v * tau + p
            p = p * tau + coefficients[axis, k]
        out[0, axis] = p
        out[1, axis] = v
        out[2, axis] = a
    return out


def evaluate_piece(piece: Piece, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration (each (4,)) of ``piece`` at local time tau."""
    out = _evaluate(piece.coefficients, float(tau))
    return out[0], out[1], out[2]


@dataclass
class Trajectory:
    pieces: list[Piece]
    t_begin: float
    timescale: float = 1.0
    reversed: bool = False
    shift: np.ndarray | None = None  # (4,) added to x, y, z, yaw

    @property
    def duration(self) -> float:
        return sum(p.duration for p in self.pieces)

    def is_finished(self, t: float) -> bool:
        return (t - self.t_begin) >= self.duration * self.timescale

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos, vel, acc) of x, y, z, yaw at absolute time t."""
        total = self.duration
        local = (t - self.t_begin) / self.timescale
        if self.reversed:
            local = total - local
        local = min(max(local, 0.0), total)
        ended = (t - self.t_begin) >= total * self.timescale
        remaining = local
        piece = self.pieces[-1]
        tau = piece.duration
        for candidate in self.pieces:
            if remaining <= candidate.duration:
                piece, tau = candidate, remaining
                break
            remaining -= candidate.duration
        pos, vel, acc = evaluate_piece(piece, tau)
        if ended:
            vel = np.zeros(4)
            acc = np.zeros(4)
        else:
            vel = vel / self.timescale
            acc = acc / self.timescale**2
            if self.reversed:
                vel = -vel
        if self.shift is not None:
            pos = pos + self.shift
        return pos, vel, acc


def parse_poly4d(memory: bytes | bytearray, offset: int, n_pieces: int) -> list[Piece] | None:
    """Pieces stored by ``TrajectoryMemory`` (uncompressed Poly4D), or None if out of bounds or not finite."""
    if n_pieces <= 0 or offset < 0 or offset + n_pieces * POLY4D_SIZE > len(memory):
        return None
    pieces = []
    for k in range(n_pieces):
        values = struct.unpack_from(POLY4D_FORMAT, memory, offset + k * POLY4D_SIZE)
        coefficients = np.array(values[:32], dtype=float).reshape(4, 8)
        duration = float(values[32])
        if not (np.all(np.isfinite(coefficients)) and math.isfinite(duration) and duration > 0):
            return None
        pieces.append(Piece(duration, coefficients))
    return pieces


def normalize_radians(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def shortest_signed_angle(start: float, goal: float) -> float:
    return normalize_radians(goal - start)


class Planner:
    """The firmware planner state machine for one drone."""

    def __init__(self) -> None:
        self.state = PlannerState.IDLE
        self.trajectory: Trajectory | None = None

    def _plan(self, t: float, pos: np.ndarray, yaw: float, vel: np.ndarray, acc: np.ndarray,
              goal: np.ndarray, goal_yaw: float, duration: float, is_linear: bool = False) -> Trajectory:
        start_yaw = normalize_radians(yaw)
        end_yaw = start_yaw + shortest_signed_angle(start_yaw, goal_yaw)
        p0 = np.append(pos, start_yaw)
        p1 = np.append(goal, end_yaw)
        if is_linear:
            coefficients = linear(p0, p1, duration)
        else:
            coefficients = seventh_order_no_jerk(p0, np.append(vel, 0.0), np.append(acc, 0.0), p1, duration)
        return Trajectory([Piece(duration, coefficients)], t_begin=t)

    def takeoff(self, t: float, pos: np.ndarray, yaw: float, height: float, hover_yaw: float, duration: float) -> bool:
        if self.state != PlannerState.IDLE:
            return False
        goal = np.array([pos[0], pos[1], height])
        self.trajectory = self._plan(t, pos, yaw, np.zeros(3), np.zeros(3), goal, hover_yaw, duration)
        self.state = PlannerState.FLYING
        return True

    def land(self, t: float, pos: np.ndarray, yaw: float, height: float, hover_yaw: float, duration: float) -> bool:
        if self.state == PlannerState.LANDING:
            return False
        goal = np.array([pos[0], pos[1], height])
        self.trajectory = self._plan(t, pos, yaw, np.zeros(3), np.zeros(3), goal, hover_yaw, duration)
        self.state = PlannerState.LANDING
        return True

    def go_to(self, t: float, pos: np.ndarray, yaw: float, vel: np.ndarray, acc: np.ndarray,
              goal: np.ndarray, goal_yaw: float, duration: float, is_linear: bool) -> None:
        self.trajectory = self._plan(t, pos, yaw, vel, acc, goal, goal_yaw, duration, is_linear)
        self.state = PlannerState.FLYING

    def start_trajectory(self, trajectory: Trajectory) -> None:
        self.trajectory = trajectory
        self.state = PlannerState.FLYING

    def stop(self) -> None:
        self.state = PlannerState.IDLE

    def disable(self) -> None:
        self.state = PlannerState.DISABLED

    def is_finished(self, t: float) -> bool:
        return self.trajectory is None or self.trajectory.is_finished(t)

    def current_goal(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The trajectory's (pos, vel, acc) at t (x, y, z, yaw), or None when idle or disabled."""
        if self.state == PlannerState.LANDING and self.is_finished(t):
            self.state = PlannerState.IDLE
            assert self.trajectory is not None
            return self.trajectory.evaluate(t)
        if self.state in (PlannerState.FLYING, PlannerState.LANDING) and self.trajectory is not None:
            return self.trajectory.evaluate(t)
        return None
