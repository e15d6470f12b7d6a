"""The simulated motion-capture system: what a Vicon or OptiTrack would report.

Every 1 / ``Mocap.rate_hz`` seconds of simulated time the system captures
every body (robots and humans): the true position plus white Gaussian noise
of std ``Mocap.noise_m`` per axis, and the true attitude. Each body is
missing from a frame with probability ``Mocap.dropout_probability``
(occlusion), independently, and is missing from every frame captured during
its scheduled ``Mocap.occlusions`` (``start_s`` after the lab starts, for
``duration_s``). A frame is delivered ``Mocap.latency_s`` after
its capture time and carries the capture time, as a real system's frame
does; consumers judge its age by that time.

Like the real bridge (``scaffold_agents.mocap``), each body's published
velocity is the least-squares slope of its own noisy positions over the last
``VELOCITY_WINDOW_S`` (never fewer than its two newest samples), with the
history cut after a gap longer than ``VELOCITY_RESET_GAP_S``:

    v = sum_i (t_i - t_mean)(p_i - p_mean) / sum_i (t_i - t_mean)^2

computed for all bodies at once (:class:`WindowVelocity`).

This module is pure: the lab calls :meth:`MocapSystem.capture` at capture
times and :meth:`MocapSystem.due` with the current time to collect the
frames to publish.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from scaffold_agents.runtime.config import Mocap


@dataclass(frozen=True)
class MocapFrame:
    """One capture: bodies seen at ``time`` (Unix s). Arrays are per visible body."""

    time: float
    frame_number: int
    body_ids: tuple[str, ...]
    positions: np.ndarray  # (B, 3)
    quaternions: np.ndarray  # (B, 4) [qx, qy, qz, qw]
    velocities: np.ndarray  # (B, 3) estimated from the noisy positions
    sequence: np.ndarray  # (B,) per-body count of published poses


VELOCITY_WINDOW_S = 0.05
VELOCITY_RESET_GAP_S = 0.25


class WindowVelocity:
    """Per-body least-squares velocity over a sliding window, for B bodies at once."""

    def __init__(self, bodies: int, rate_hz: float, window_s: float = VELOCITY_WINDOW_S,
                 reset_gap_s: float = VELOCITY_RESET_GAP_S) -> None:
        self.window_s = window_s
        self.reset_gap_s = reset_gap_s
        k = int(min(32, max(3, np.ceil(window_s * rate_hz) + 2)))
        self._t = np.zeros((bodies, k))
        self._p = np.zeros((bodies, k, 3))
        self._n = np.zeros(bodies, dtype=np.int64)  # samples held, newest in the last column

    def update(self, t: float, seen: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Add the samples of the ``seen`` bodies (positions (B, 3)) at t; velocities (B, 3) of all."""
        idx = np.flatnonzero(seen)
        k = self._t.shape[1]
        if idx.size:
            stale = (self._n[idx] > 0) & (t - self._t[idx, -1] > self.reset_gap_s)
            self._n[idx[stale]] = 0
            self._t[idx, :-1] = self._t[idx, 1:]
            self._p[idx, :-1] = self._p[idx, 1:]
            self._t[idx, -1] = t
            self._p[idx, -1] = positions[idx]
            self._n[idx] = np.minimum(self._n[idx] + 1, k)
        column = np.arange(k)
        held = column[None, :] >= (k - self._n)[:, None]
        recent = self._t >= (t - self.window_s - 1e-9)
        newest_two = column[None, :] >= k - 2
        w = (held & (recent | newest_two)).astype(float)
        count = w.sum(axis=1)
        safe = np.maximum(count, 1.0)
        t_mean = (w * self._t).sum(axis=1) / safe
        dt = (self._t - t_mean[:, None]) * w
        p_mean = (w[:, :, None] * self._p).sum(axis=1) / safe[:, None]
        num = (dt[:, :, None] * (self._p - p_mean[:, None, :])).sum(axis=1)
        den = (dt * dt).sum(axis=1)
        ok = (count >= 2) & (den > 0)
        out = np.zeros((self._t.shape[0], 3))
        out[ok] = num[ok] / den[ok, None]
        return out


class MocapSystem:
    def __init__(self, config: Mocap, rng: np.random.Generator, body_ids: list[str], t0: float = 0.0) -> None:
        """``t0`` is when the lab started: occlusion windows are relative to it."""
        self.config = config
        self.rng = rng
        self.body_ids = list(body_ids)
        index = {body: k for k, body in enumerate(self.body_ids)}
        self._occlusions = [
            (index[o.body], t0 + o.start_s, t0 + o.start_s + o.duration_s)
            for o in config.occlusions if o.body in index
        ]
        self._velocity = WindowVelocity(len(body_ids), config.rate_hz)
        self._sequence = np.zeros(len(body_ids), dtype=np.int64)
        self._queue: deque[tuple[float, MocapFrame]] = deque()
        self.frames_captured = 0
        self.bodies_dropped = 0

    def occlude(self, body: str, begin: float, end: float) -> None:
        """Hide ``body`` from every frame captured in [begin, end) (a fault injected at run time)."""
        if body not in self.body_ids:
            raise KeyError(body)
        self._occlusions.append((self.body_ids.index(body), begin, end))

    @property
    def period_s(self) -> float:
        return 1.0 / self.config.rate_hz

    def capture(self, t: float, positions: np.ndarray, quaternions: np.ndarray) -> MocapFrame:
        """Capture every body (``body_ids`` order) at time t; the frame is delivered at t + latency."""
        body_ids = self.body_ids
        n = len(body_ids)
        noisy = np.asarray(positions, dtype=float) + self.rng.normal(0.0, self.config.noise_m, size=(n, 3)) \
            if self.config.noise_m > 0 else np.array(positions, dtype=float)
        if self.config.dropout_probability > 0:
            seen = self.rng.random(n) >= self.config.dropout_probability
        else:
            seen = np.ones(n, dtype=bool)
        for k, begin, end in self._occlusions:
            if begin <= t < end:
                seen[k] = False
        self.bodies_dropped += int(n - seen.sum())
        velocities = self._velocity.update(t, seen, noisy)
        frame = MocapFrame(
            time=t,
            frame_number=self.frames_captured,
            body_ids=tuple(b for b, s in zip(body_ids, seen) if s),
            positions=noisy[seen],
            quaternions=np.asarray(quaternions, dtype=float)[seen],
            velocities=velocities[seen],
            sequence=self._sequence[seen].copy(),
        )
        self._sequence[seen] += 1
        self.frames_captured += 1
        self._queue.append((t + self.config.latency_s, frame))
        return frame

    def due(self, now: float) -> list[MocapFrame]:
        """Frames whose delivery time has come, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= now + 1e-9:
            out.append(self._queue.popleft()[1])
        return out

    @property
    def next_delivery(self) -> float:
        return self._queue[0][0] if self._queue else float("inf")
