"""The mocap bridge: one reader thread per connection, one supervisor.

``waitForNextFrame()`` blocks inside native code (with the GIL released), so
each connection gets its own reader thread, which connects, then loops: wait
for a frame, read the clock at once, turn the frame into Poses
(:class:`~scaffold_agents.mocap.tracker.FrameProcessor`), publish them. That
path is short on purpose: no logging, no allocation beyond the Poses.

The supervisor (:meth:`Bridge.run`, in the caller's thread) never touches the
library. Ten times a second it:

- expires bodies when no frame arrives at all (a stalled stream reports every
  body lost; nothing is ever republished);
- declares the connection dead when connecting takes longer than
  ``connect_timeout_s``, when no frame with a body has arrived for
  ``frame_timeout_s``, or when the reader's call raised; then reconnects after
  an exponential backoff (``backoff_initial_s`` doubling to
  ``backoff_max_s``, reset once a connection has streamed for
  ``healthy_after_s``). A reader still blocked in the library cannot be
  interrupted: it is abandoned (its generation is retired, so whatever it
  returns later is dropped), and if ``max_stuck_calls`` of them pile up the
  bridge exits with code 3 so that its service manager restarts the process
  cleanly (for vicon at the first one: its frame call spins on a lost server).
  Systems whose ``connect()`` returns a process-wide instance (fzmotion) are
  never reopened in-process, and vicon's ``connect()``, which retries by
  itself, is never abandoned for taking long;
- every ``status_period_s``, publishes a :class:`MocapStatus` and prints its
  console line, and logs the processor's events (lost, back, unknown, ...).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from scaffold_agents.errors import UserError
from scaffold_agents.mocap.status import MocapStatus, alive_key, console_line, status_key
from scaffold_agents.mocap.systems import Backend, BackendUnavailable
from scaffold_agents.mocap.tracker import Event, FrameProcessor
from scaffold_agents.runtime import keys
from scaffold_agents.runtime.transport import Transport
from scaffold_agents.runtime.wire import BridgeState

log = logging.getLogger("scaffold.mocap")

EXIT_STUCK = 3


@dataclass(frozen=True)
class BridgeSettings:
    fleet: str
    system: str
    host: str = ""
    name: str = "mocap"
    expected_rate_hz: float = 100.0
    status_period_s: float = 1.0
    frame_timeout_s: float = 1.0
    connect_timeout_s: float = 5.0
    backoff_initial_s: float = 0.25
    backoff_max_s: float = 8.0
    healthy_after_s: float = 5.0
    max_stuck_calls: int = 4
    reopen_in_process: bool = True  # False for systems whose connect() returns a singleton
    exclusive: bool = False  # True: a new connection waits until the abandoned call has returned
    tick_s: float = 0.05


class _Reader:
    """One connection attempt and its frame loop, in its own daemon thread."""

    def __init__(self, bridge: "Bridge", generation: int) -> None:
        self.bridge = bridge
        self.generation = generation
        self.started = time.monotonic()
        self.connected_at: float | None = None
        self.last_frame: float | None = None  # monotonic, any frame
        self.last_useful: float | None = None  # monotonic, a frame with at least one body
        self.error: BaseException | None = None
        self.finished = False
        self.thread = threading.Thread(target=self._run, name=f"mocap-reader-{generation}", daemon=True)

    @property
    def current(self) -> bool:
        return self.generation == self.bridge._generation and not self.bridge._stopping.is_set()

    def _run(self) -> None:
        bridge = self.bridge
        try:
            backend = bridge._connect()
            if not self.current:
                return
            self.connected_at = time.monotonic()
            bridge._on_connected(self)
            processor, transport = bridge.processor, bridge.transport
            pose_keys, stats = bridge._pose_keys, bridge._stats
            while self.current:
                backend.waitForNextFrame()
                wall = time.time()
                mono = time.monotonic()
                if not self.current:
                    break  # a retired connection's frame is never published
                rigid_bodies = backend.rigidBodies
                self.last_frame = mono
                if rigid_bodies:
                    self.last_useful = mono
                poses = processor.process(wall, mono, rigid_bodies)
                for pose in poses:
                    transport.publish(pose_keys[pose.body], pose)
                if poses:
                    stats.record(time.time() - poses[0].t, time.monotonic() - mono)
        except BaseException as exc:  # the library's errors arrive as RuntimeError; keep anything for the report
            self.error = exc
        finally:
            self.finished = True


class _Stats:
    """Ages and processing times of the published frames since the last status."""

    def __init__(self) -> None:
        self._ages: list[float] = []
        self._processing: list[float] = []
        self._lock = threading.Lock()

    def record(self, age_s: float, processing_s: float) -> None:
        with self._lock:
            if len(self._ages) < 100_000:
                self._ages.append(age_s)
                self._processing.append(processing_s)

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            ages, self._ages = self._ages, []
            processing, self._processing = self._processing, []
        return np.array(ages), np.array(processing)


class Bridge:
    """Republishes one mocap system's rigid bodies on the fleet's mocap keys."""

    def __init__(self, processor: FrameProcessor, connect: Callable[[], Backend], transport: Transport,
                 settings: BridgeSettings, *, console: Callable[[str], None] | None = None) -> None:
        self.processor = processor
        self.transport = transport
        self.settings = settings
        self._connect_fn = connect
        self._console = console
        self._pose_keys = {fid: keys.mocap(settings.fleet, fid) for fid in processor.body_map.ids}
        self._status_key = status_key(settings.fleet, settings.name)
        self._stats = _Stats()
        self._generation = 0
        self._stopping = threading.Event()
        self._reader: _Reader | None = None
        self._abandoned: list[_Reader] = []
        self._next_attempt = 0.0
        self._failures_in_a_row = 0
        self._fatal: BaseException | None = None
        self._last_failure = ""
        self.attempts = 0  # connections started (the first one included)
        self.connect_calls = 0
        self.state: BridgeState = "connecting"
        self.detail = ""
        self.last_status: MocapStatus | None = None
        self._last_status_at: float | None = None
        self._last_status_frames = 0
        self._lock = threading.Lock()

    # -- called from reader threads ---------------------------------------------------------------

    def _connect(self) -> Backend:
        with self._lock:
            self.connect_calls += 1
        return self._connect_fn()

    def _on_connected(self, reader: _Reader) -> None:
        self.processor.restart()
        log.info("connected to %s at %s", self.settings.system, self.settings.host or "-")

    # -- the supervisor ---------------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> int:
        """Supervise until ``stop`` is set; return the exit code (0, or EXIT_STUCK)."""
        self.transport.declare_token(alive_key(self.settings.fleet, self.settings.name))
        next_status = time.monotonic() + self.settings.status_period_s
        self._last_status_at = time.monotonic()
        try:
            while not stop.is_set():
                now = time.monotonic()
                before = self.state
                code = self._supervise(now)
                if code is not None:
                    return code
                self._report_events()
                if now >= next_status or self.state != before:
                    # Periodically, and at once when the state changes (an operator hears of a stall now).
                    next_status = now + self.settings.status_period_s
                    self.publish_status()
                stop.wait(self.settings.tick_s)
            return 0
        finally:
            reader = self._reader
            self.state = "stopped"
            self._retire()
            self._stopping.set()
            self.publish_status()
            if reader is not None:
                reader.thread.join(timeout=1.0)

    def _supervise(self, now: float) -> int | None:
        s = self.settings
        if self._fatal is not None:
            raise self._fatal
        reader = self._reader
        if reader is None:
            if now >= self._next_attempt and self._previous_gone():
                self._start_reader()
            return self._check_stuck()
        if reader.finished:
            error = reader.error
            if isinstance(error, (BackendUnavailable, UserError)):
                self._fatal = error
                raise error
            self._lost(f"{type(error).__name__}: {error}" if error else "the frame loop ended", now)
            return None
        if reader.connected_at is None:
            self.state = "connecting"
            waited = now - reader.started
            if waited > s.connect_timeout_s and s.reopen_in_process:
                self._lost(f"no connection after {s.connect_timeout_s:g} s", now)
            elif waited > 1.0:
                self.detail = f"connecting for {waited:.0f} s" + (f" (before: {self._last_failure})"
                                                                  if self._last_failure else "")
            return self._check_stuck()
        self.processor.expire(now)
        last = reader.last_useful if reader.last_useful is not None else reader.connected_at
        silence = now - last
        if silence > s.frame_timeout_s:
            if s.reopen_in_process:
                self._lost(f"no frame with a body for {silence:.1f} s", now)
            else:
                self.state = "stalled"
                self.detail = (f"no frame with a body for {silence:.1f} s "
                               f"(waiting: {s.system} cannot be reopened in-process)")
            return self._check_stuck()
        if reader.last_useful is not None and silence > self.processor.settings.lost_after_s:
            # Silent, not yet given up on: every body is already reported lost.
            self.state = "stalled"
            self.detail = f"no frame with a body for {silence:.2f} s"
            return None
        clock_state = self.processor.clock.state
        self.state = "streaming" if clock_state == "live" else clock_state
        self.detail = ""
        if self._failures_in_a_row and reader.last_useful is not None and now - reader.connected_at > s.healthy_after_s:
            self._failures_in_a_row = 0
        return None

    def _start_reader(self) -> None:
        self.attempts += 1
        self._generation += 1
        self._reader = _Reader(self, self._generation)
        self._reader.thread.start()

    def _previous_gone(self) -> bool:
        """May a new connection open? Not while an exclusive system's abandoned call is still out."""
        self._abandoned = [r for r in self._abandoned if r.thread.is_alive()]
        return not (self._abandoned and (self.settings.exclusive or not self.settings.reopen_in_process))

    def _retire(self) -> None:
        """End the current connection's generation: nothing it returns will be published."""
        reader = self._reader
        self._generation += 1
        self._reader = None
        if reader is not None and reader.thread.is_alive():
            self._abandoned.append(reader)

    def _lost(self, why: str, now: float) -> None:
        self._retire()
        self.processor.lose_all("the connection was lost")
        self._failures_in_a_row += 1
        delay = min(self.settings.backoff_initial_s * 2 ** (self._failures_in_a_row - 1), self.settings.backoff_max_s)
        self._next_attempt = now + delay
        self.state = "connecting"
        self._last_failure = why
        self.detail = f"{why}; reconnecting in {delay:.2f} s"
        log.warning("%s at %s: %s", self.settings.system, self.settings.host or "-", self.detail)

    def _check_stuck(self) -> int | None:
        stuck = [r for r in self._abandoned if r.thread.is_alive()]
        self._abandoned = stuck
        if len(stuck) >= self.settings.max_stuck_calls:
            self.detail = (f"{len(stuck)} calls into the {self.settings.system} library never returned: "
                           "exiting for a restart")
            log.error("%d calls into the %s library never returned; exiting so that the service manager "
                      "restarts the bridge", len(stuck), self.settings.system)
            return EXIT_STUCK
        return None

    @property
    def reconnects(self) -> int:
        return max(0, self.attempts - 1)

    @property
    def stuck_calls(self) -> int:
        return sum(1 for r in self._abandoned if r.thread.is_alive())

    # -- reporting -----------------------------------------------------------------------------------

    def _report_events(self) -> None:
        for event in self.processor.drain_events():
            self._log_event(event)

    def _log_event(self, event: Event) -> None:
        level = logging.INFO if event.kind in ("back", "unknown") else logging.WARNING
        who = f"rigid body {event.body!r}" if event.kind == "unknown" else (event.body or "stream")
        log.log(level, "%s %s: %s", who, event.kind, event.detail)

    def status(self) -> MocapStatus:
        now = time.monotonic()
        snap = self.processor.snapshot()
        ages, processing = self._stats.take()
        elapsed = now - (self._last_status_at or now)
        rate = (snap["frames"] - self._last_status_frames) / elapsed if elapsed > 0 else 0.0
        self._last_status_at, self._last_status_frames = now, snap["frames"]
        ms = lambda values, q: float(np.percentile(values, q) * 1e3) if values.size else 0.0  # noqa: E731
        return MocapStatus(
            bridge=self.settings.name, t=time.time(), system=self.settings.system, host=self.settings.host,
            state=self.state, frame_rate_hz=max(rate, 0.0), expected_rate_hz=self.settings.expected_rate_hz,
            frame_period_ms=(snap["period_s"] or 0.0) * 1e3, frames=snap["frames"],
            dropped_frames=snap["dropped"], gaps=snap["gaps"] + snap["bursts"], held_frames=snap["held"],
            repeated_frames=snap["repeated"],
            reconnects=self.reconnects, capture_latency_ms=self.processor.settings.latency_s * 1e3,
            age_p50_ms=max(ms(ages, 50), 0.0), age_p99_ms=max(ms(ages, 99), 0.0),
            processing_p99_ms=max(ms(processing, 99), 0.0), poses=snap["poses"],
            bodies_tracked=snap["tracked"], bodies_lost=snap["lost"], bodies_never_seen=snap["never_seen"],
            unknown_bodies={name[:64]: count for name, count in list(snap["unknown"].items())[:256]},
            invalid_samples=snap["invalid"], velocity_resets=snap["velocity_resets"], detail=self.detail[:256],
        )

    def publish_status(self) -> MocapStatus:
        status = self.status()
        self.last_status = status
        try:
            self.transport.publish(self._status_key, status)
        except Exception:  # a closing session must not hide the status line
            log.exception("could not publish the bridge status")
        if self._console is not None:
            self._console(console_line(status))
        return status
