"""Frames in, Poses out: the bridge's bookkeeping, with no threads, sockets or clock reads.

``FrameProcessor.process(arrival_wall, arrival_mono, rigid_bodies)`` takes one
frame as the ``motioncapture`` package gives it (a mapping from rigid-body
name to an object with ``position`` (3,) and ``rotation`` (w, x, y, z
attributes)) and returns the Poses to publish, one per fleet body that was
seen and valid in this frame:

- ``t`` is the capture time: the arrival wall time minus the system's declared
  latency; a frame whose arrival time cannot be trusted (see
  :mod:`scaffold_agents.mocap.clock`) is not published at all;
- ``velocity`` is the least-squares estimate over the body's recent samples
  (:mod:`scaffold_agents.mocap.velocity`), on the monotonic arrival clock so a
  wall-clock step cannot corrupt it;
- ``seq`` counts that body's Poses, across reconnections.

Nothing is ever republished: a body missing from a frame simply gets no Pose,
and after ``lost_after_s`` without it the processor records a "lost" event
(and "back" when it returns). A body whose pose stays bit-identical for
``frozen_after_s`` (a backend repeating a last-known pose; real cameras
always jitter in the last bits) is treated as missing too. Unknown names are
counted, never published; invalid samples (non-finite numbers, a degenerate
quaternion; qualisys reports an occluded body as NaN) are counted and
skipped. With ``drop_repeated_frames``, a frame in which every body is
bit-identical to its previous sample is a repeat of the last frame (a backend
polled faster than its cameras) and is skipped whole.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from scaffold_agents.mocap.clock import FrameClock, Verdict
from scaffold_agents.mocap.geometry import FrameTransform
from scaffold_agents.mocap.naming import BodyMap
from scaffold_agents.mocap.velocity import VelocityEstimator
from scaffold_agents.runtime import wire
from scaffold_agents.runtime.config import Box

MAX_UNKNOWN_NAMES = 64  # distinct unknown names remembered (the rest are counted together)


@dataclass(frozen=True)
class TrackerSettings:
    source: str  # the Pose's source field: the mocap system's name
    latency_s: float = 0.0  # camera exposure -> frame delivered, declared for the system
    lost_after_s: float = 0.1
    frozen_after_s: float = 0.0  # 0: off (the mock backend's bodies never move)
    # Skip a frame in which every body is bit-identical to its previous sample: a backend
    # polled faster than its cameras (qualisys asks for the current frame) repeats frames.
    drop_repeated_frames: bool = False
    velocity_window_s: float = 0.05
    velocity_reset_gap_s: float = 0.25
    max_speed_mps: float = 10.0
    outside_margin_m: float = 0.5  # poses this far outside the arena suggest a wrong frame


@dataclass(frozen=True)
class Event:
    """Something an operator should hear about."""

    kind: str  # "lost" | "back" | "frozen" | "unknown" | "invalid" | "outside" | "gap"
    body: str  # fleet id, or the unknown rigid-body name ("" for stream events)
    detail: str


@dataclass
class _Body:
    estimator: VelocityEstimator
    seq: int = 0
    published: int = 0
    last_seen: float | None = None  # monotonic arrival of the last valid sample
    lost: bool = False
    last_raw: tuple | None = None
    raw_since: float = 0.0  # when last_raw first appeared
    frozen: bool = False
    outside_reported: bool = False


@dataclass
class Counters:
    frames: int = 0
    published_frames: int = 0
    poses: int = 0
    invalid: int = 0
    repeated: int = 0
    unknown: Counter = field(default_factory=Counter)


class FrameProcessor:
    """Turns frames into Poses for one bridge; thread-safe (one lock, short sections)."""

    def __init__(self, body_map: BodyMap, settings: TrackerSettings, transform: FrameTransform | None = None,
                 arena: Box | None = None, clock: FrameClock | None = None) -> None:
        self.body_map = body_map
        self.settings = settings
        self.transform = transform or FrameTransform()
        self.arena = arena
        self.clock = clock or FrameClock()
        self.counters = Counters()
        self._bodies = {
            fid: _Body(VelocityEstimator(settings.velocity_window_s, reset_gap_s=settings.velocity_reset_gap_s,
                                         max_speed_mps=settings.max_speed_mps))
            for fid in body_map.ids
        }
        self._events: list[Event] = []
        self._lock = threading.Lock()

    # -- the frame path (the bridge's reader thread) -------------------------------------------

    def process(self, arrival_wall: float, arrival_mono: float, rigid_bodies: Mapping[str, Any]) -> list[wire.Pose]:
        with self._lock:
            samples = []
            for name, rigid_body in rigid_bodies.items():
                fid = self.body_map.id_for(name)
                if fid is None:
                    self._unknown(name)
                    continue
                sample = self._read(fid, rigid_body)
                if sample is not None:
                    samples.append((fid, sample))
            if self.settings.drop_repeated_frames and samples and all(
                self._bodies[fid].last_raw == (*p, *q) for fid, (p, q) in samples
            ):
                # The same frame again (a backend polled faster than the cameras): not news.
                self.counters.repeated += 1
                return []
            verdict = self.clock.on_frame(arrival_mono)
            self.counters.frames += 1
            if verdict is Verdict.HOLD:
                # The arrival times around a gap or burst are not the bodies' times.
                for body in self._bodies.values():
                    body.estimator.reset()
            seen: set[str] = set()
            out: list[wire.Pose] = []
            t_capture = arrival_wall - self.settings.latency_s
            for fid, (position, q_wxyz) in samples:
                body = self._bodies[fid]
                if self._frozen(fid, body, arrival_mono, position, q_wxyz):
                    continue
                seen.add(fid)
                body.last_seen = arrival_mono
                if body.lost:
                    body.lost = False
                    self._events.append(Event("back", fid, "back in view"))
                position = self.transform.position(position)
                if verdict is Verdict.HOLD:
                    continue
                velocity = body.estimator.update(arrival_mono, position)
                if verdict is Verdict.WARMUP:
                    continue
                orientation = self.transform.orientation(q_wxyz)
                self._check_outside(fid, body, position)
                pose = wire.Pose(
                    body=fid, t=t_capture, position=position, orientation=orientation,
                    velocity=velocity, seq=body.seq, source=self.settings.source,
                )
                body.seq += 1
                body.published += 1
                out.append(pose)
            self._expire(arrival_mono, seen)
            if out:
                self.counters.published_frames += 1
                self.counters.poses += len(out)
            return out

    def _read(self, fid: str,
              rigid_body: Any) -> tuple[tuple[float, float, float], tuple[float, float, float, float]] | None:
        try:
            p = rigid_body.position
            x, y, z = p.tolist() if hasattr(p, "tolist") else p
            rotation = rigid_body.rotation
            q = (float(rotation.w), float(rotation.x), float(rotation.y), float(rotation.z))
            position = (float(x), float(y), float(z))
        except (AttributeError, TypeError, ValueError):
            self._invalid(fid, "unreadable sample")
            return None
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and 0.5 < norm < 2.0):
            self._invalid(fid, f"non-finite position or degenerate quaternion (|q| = {norm:.3g})")
            return None
        return position, q

    def _frozen(self, fid: str, body: _Body, now: float, position: tuple, q: tuple) -> bool:
        raw = (*position, *q)
        limit = self.settings.frozen_after_s
        if limit <= 0:
            body.last_raw = raw
            return False
        if raw != body.last_raw:
            body.last_raw = raw
            body.raw_since = now
            if body.frozen:
                body.frozen = False
            return False
        if now - body.raw_since > limit:
            if not body.frozen:
                body.frozen = True
                self._events.append(Event(
                    "frozen", fid, f"pose bit-identical for {now - body.raw_since:.2f} s: treated as not seen"))
            return True
        return False

    def _check_outside(self, fid: str, body: _Body, position: tuple) -> None:
        if self.arena is None or body.outside_reported:
            return
        if not self.arena.contains(position, margin=self.settings.outside_margin_m):
            body.outside_reported = True
            self._events.append(Event(
                "outside", fid, f"at {[round(c, 3) for c in position]}, outside the arena "
                f"{list(self.arena.min)}..{list(self.arena.max)}: check --origin, --yaw-deg and --up"))

    def _unknown(self, name: str) -> None:
        counts = self.counters.unknown
        if name not in counts and len(counts) >= MAX_UNKNOWN_NAMES:
            name = "(others)"
        if counts[name] == 0:
            self._events.append(Event("unknown", name, "not a robot or human of the fleet: ignored "
                                      "(map it with --map NAME=ID if it is one)"))
        counts[name] += 1

    def _invalid(self, fid: str, why: str) -> None:
        if self.counters.invalid == 0 or self.counters.invalid % 1000 == 0:
            self._events.append(Event("invalid", fid, why))
        self.counters.invalid += 1

    def _expire(self, now: float, seen: set[str]) -> None:
        limit = self.settings.lost_after_s
        for fid, body in self._bodies.items():
            if fid in seen or body.lost or body.last_seen is None:
                continue
            if now - body.last_seen > limit:
                body.lost = True
                body.estimator.reset()
                self._events.append(Event("lost", fid, f"not in the frames for {now - body.last_seen:.2f} s: "
                                          "no poses until it is back"))

    # -- the supervisor's side -------------------------------------------------------------------

    def expire(self, now_mono: float) -> None:
        """Mark bodies lost when no frame at all arrives (a stalled stream)."""
        with self._lock:
            self._expire(now_mono, set())

    def lose_all(self, why: str) -> None:
        """The stream is gone: every body in view is lost now."""
        with self._lock:
            for fid, body in self._bodies.items():
                if body.last_seen is not None and not body.lost:
                    body.lost = True
                    body.estimator.reset()
                    self._events.append(Event("lost", fid, f"{why}: no poses until it is back"))

    def restart(self) -> None:
        """A new connection: relearn the frame rhythm, forget the velocity history."""
        with self._lock:
            self.clock.restart()
            for body in self._bodies.values():
                body.estimator.reset()
                body.last_raw = None

    def drain_events(self) -> list[Event]:
        with self._lock:
            events, self._events = self._events, []
            return events

    def snapshot(self) -> dict:
        """Counters and per-body state, for the status message."""
        with self._lock:
            clock = self.clock
            return {
                "frames": self.counters.frames,
                "published_frames": self.counters.published_frames,
                "poses": self.counters.poses,
                "invalid": self.counters.invalid,
                "repeated": self.counters.repeated,
                "unknown": dict(self.counters.unknown),
                "dropped": clock.dropped,
                "gaps": clock.gaps,
                "bursts": clock.bursts,
                "held": clock.held,
                "clock_state": clock.state,
                "period_s": clock.period_s,
                "velocity_resets": sum(b.estimator.resets for b in self._bodies.values()),
                "tracked": sorted(f for f, b in self._bodies.items() if b.last_seen is not None and not b.lost),
                "lost": sorted(f for f, b in self._bodies.items() if b.lost),
                "never_seen": sorted(f for f, b in self._bodies.items() if b.last_seen is None),
                "published": {f: b.published for f, b in self._bodies.items()},
            }
