"""The simulated lab as one real-time process: sockets, simulation, mocap and truth.

One thread runs one event loop: it sleeps in ``select()`` on the drones'
UDP sockets until a datagram arrives or the next event is due (the next
10 ms control tick, a mocap frame's delivery time), then

1. handles the waiting datagrams, advancing the simulation to each one's
   arrival before applying it (so a setpoint takes effect when it arrives),
2. advances the simulation to now (:class:`~scaffold_agents.sim.core.SimCore`),
3. sends due log data to each drone's link peer,
4. hands due mocap frames and ground-truth snapshots to the sink (Zenoh).

The simulation clock is this machine's Unix time (a
:class:`~scaffold_agents.runtime.bus.WallClock`, the robots' own), so wire
timestamps are absolute and agree with every process that reads them; a
wall-clock step moves the physics with it, as it moves every age the robots
compute (machines are kept in step by chrony). cflib is wall-clock based, so
the lab runs in real time; a stall (the loop not scheduled) is caught up in
one go when it wakes.

Thread safety: :meth:`Lab.snapshot` and :meth:`Lab.call` take the loop's
lock, so a test can inspect or poke the simulation from another thread.
"""

from __future__ import annotations

import logging
import selectors
import threading
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from scaffold_agents.runtime.bus import Clock, WallClock
from scaffold_agents.runtime.config import Fleet
from scaffold_agents.sim.control import LabControl
from scaffold_agents.sim.core import CrowdLike, SimCore
from scaffold_agents.sim.mocap import MocapFrame, MocapSystem
from scaffold_agents.sim.physics import quaternions
from scaffold_agents.sim.udp_server import CrtpServer

log = logging.getLogger(__name__)

IDENTITY_QUATERNION = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class TruthSnapshot:
    """Ground truth at ``time`` for scoring: every robot and human."""

    time: float
    robot_ids: tuple[str, ...]
    robot_positions: np.ndarray  # (N, 3)
    robot_velocities: np.ndarray  # (N, 3) position rate, wind included
    robot_attitudes: np.ndarray  # (N, 2) [roll, pitch] rad
    robot_thrust_n: np.ndarray  # (N,)
    robot_estimates: np.ndarray  # (N, 3) onboard position estimate
    robot_supervisor: tuple[int, ...]  # supervisor.info bitfield per robot
    wind_velocity: np.ndarray  # (N, 3) d_v
    wind_accel: np.ndarray  # (N, 3) d_a
    human_ids: tuple[str, ...]
    human_positions: np.ndarray  # (H, 3)
    human_velocities: np.ndarray  # (H, 3)


class LabSink(Protocol):
    """Where the lab's mocap frames and ground truth go (Zenoh in production)."""

    def mocap(self, frame: MocapFrame) -> None: ...

    def truth(self, snapshot: TruthSnapshot) -> None: ...

    def close(self) -> None: ...


def load_crowd(fleet: Fleet) -> CrowdLike | None:
    """The crowd simulator for the fleet's humans, or None if it has none."""
    if not fleet.humans:
        return None
    from scaffold_agents.sim.humans import Crowd  # the social-force crowd (the prediction engineer's module)

    return Crowd.from_fleet(fleet)


class Lab:
    def __init__(
        self,
        fleet: Fleet,
        sink: LabSink | None = None,
        crowd: CrowdLike | None | str = "fleet",
        clock: Clock | None = None,
    ) -> None:
        simulated = [r for r in fleet.robots if r.simulated]
        self.fleet = fleet
        self.clock = clock or WallClock()
        self.sink = sink
        if crowd == "fleet":
            crowd = load_crowd(fleet)
        t0 = self.clock.now()
        self.core = SimCore(fleet, t0, crowd=crowd if not isinstance(crowd, str) else None, robots=simulated)
        self.mocap = MocapSystem(fleet.mocap, self.core.rng_mocap, self.core.robot_ids + self.core.human_ids, t0)
        self.core.add_sampler(fleet.mocap.rate_hz, self._capture_mocap)
        self._truth_pending: list[TruthSnapshot] = []
        self.core.add_sampler(fleet.sim.truth_rate_hz, self._capture_truth)
        self.selector = selectors.DefaultSelector()
        self.server = CrtpServer([(r.id, r.uri) for r in simulated], self.core.firmwares, self.selector)
        self.control: LabControl | None = None
        if fleet.sim.control_port is not None:
            try:
                self.control = LabControl(fleet.sim.control_port, self.mocap, self.server)
            except BaseException:
                self.server.close()
                raise
            self.selector.register(self.control.sock, selectors.EVENT_READ, self.control)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.loop_turns = 0
        self.started_at = t0
        self.max_lag_s = 0.0

    # -- samplers (called inside core.advance) -----------------------------
    def _capture_mocap(self, t: float) -> None:
        core = self.core
        robot_q = quaternions(core.drones.truth.attitude)
        humans = core.human_positions(t)
        positions = np.vstack([core.drones.truth.position, humans]) if len(humans) else core.drones.truth.position
        quats = np.vstack([robot_q, np.tile(IDENTITY_QUATERNION, (len(humans), 1))]) if len(humans) else robot_q
        self.mocap.capture(t, positions, quats)

    def _capture_truth(self, t: float) -> None:
        self._truth_pending.append(self._truth(t))

    def _truth(self, t: float) -> TruthSnapshot:
        core = self.core
        d = core.drones
        return TruthSnapshot(
            time=t,
            robot_ids=tuple(core.robot_ids),
            robot_positions=d.truth.position.copy(),
            robot_velocities=d.truth.position_rate.copy(),
            robot_attitudes=d.truth.attitude.copy(),
            robot_thrust_n=d.truth.thrust_n.copy(),
            robot_estimates=d.estimator.position.copy(),
            robot_supervisor=tuple(fw.supervisor_info() for fw in core.firmwares),
            wind_velocity=d.d_v.copy(),
            wind_accel=d.d_a.copy(),
            human_ids=tuple(core.human_ids),
            human_positions=core.human_positions(t),
            human_velocities=core.human_velocities(),
        )

    # -- the loop ------------------------------------------------------------
    def _next_event(self) -> float:
        return min(self.core.next_tick_time, self.mocap.next_delivery)

    def turn(self, timeout: float) -> None:
        """One loop turn: wait up to ``timeout`` for datagrams, then do everything due."""
        events = self.selector.select(max(0.0, timeout))
        now = self.clock.now()
        with self.lock:
            self.loop_turns += 1
            for key, _ in events:
                if key.data is self.control:
                    self.control.handle(now)
                else:
                    self.server.receive(key.data, now, self.core.advance)
            lag = now - self.core.t
            if lag > self.max_lag_s:
                self.max_lag_s = lag
            self.core.advance(now)
            self.server.flush(now)
            frames = self.mocap.due(now)
            truths, self._truth_pending = self._truth_pending, []
        if self.sink is not None:
            for frame in frames:
                self.sink.mocap(frame)
            for snapshot in truths:
                self.sink.truth(snapshot)

    def run(self, duration_s: float | None = None) -> None:
        """Run in this thread until :meth:`stop` or for ``duration_s`` seconds."""
        end = None if duration_s is None else self.clock.now() + duration_s
        while not self._stop.is_set():
            now = self.clock.now()
            if end is not None and now >= end:
                break
            wake = self._next_event()
            if end is not None:
                wake = min(wake, end)
            self.turn(min(wake - now, 0.1))

    def start(self) -> "Lab":
        """Run the loop in a background thread (for tests and embedding)."""
        self._thread = threading.Thread(target=self.run, name="scaffold-sim-lab", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def close(self) -> None:
        self.stop()
        self.server.close()
        if self.control is not None:
            self.selector.unregister(self.control.sock)
            self.control.close()
        self.selector.close()
        if self.sink is not None:
            self.sink.close()

    def __enter__(self) -> "Lab":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- inspection ------------------------------------------------------------
    def call(self, fn: Callable[[SimCore], Any]) -> Any:
        """Run ``fn(core)`` under the loop's lock and return its result."""
        with self.lock:
            return fn(self.core)

    def snapshot(self) -> TruthSnapshot:
        with self.lock:
            return self._truth(self.core.t)
