"""The planning cycle in a worker process of the robot process.

Python's GIL is real: the planner's compiled kernels hold it for milliseconds,
and the tracking loop must tick every 10 ms within 2 ms. So the predictor and
the planner run in a child process (spawned, not forked: the parent has zenoh
and cflib threads) and talk to the robot over a pipe: one
:class:`~scaffold_agents.robot.planning.PlanningInputs` in, one
:class:`~scaffold_agents.robot.planning.PlanningOutputs` out, per cycle.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import time
from multiprocessing.connection import Connection

from scaffold_agents.robot.planning import PlanningInputs, PlanningOutputs
from scaffold_agents.runtime.realtime import make_background, make_normal, realtime_allowed

log = logging.getLogger("scaffold.robot.planning")


class WorkerError(RuntimeError):
    """The planning worker died, or did not answer in time."""


def _serve(conn: Connection, fleet_path: str, robot_id: str) -> None:
    # The parent handles SIGINT/SIGTERM (it must land first); the worker just follows its pipe.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Started from the robot's real-time threads: the search must compete like any other job,
    # and below the robot's own loops when those cannot be real-time (runtime/realtime.py).
    make_normal()
    if not realtime_allowed():
        make_background()
    from scaffold_agents.robot.blocks import build_planning_cycle
    from scaffold_agents.runtime.config import load_fleet

    try:
        cycle = build_planning_cycle(load_fleet(fleet_path), robot_id)
    except Exception as exc:
        conn.send(("error", -1, f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", -1, os.getpid()))
    while True:
        try:
            inputs = conn.recv()
        except (EOFError, OSError):
            return
        if inputs is None:
            return
        seq, inputs = inputs
        try:
            conn.send(("ok", seq, cycle.run(inputs)))
        except Exception as exc:  # a bug in a block must not kill the robot: report it, keep serving
            log.exception("planning cycle failed")
            conn.send(("error", seq, f"{type(exc).__name__}: {exc}"))


class PlanningWorker:
    """A planning cycle in its own process; call it like ``PlanningCycle.run``.

    A worker that dies is started again on the next call (at most ``max_restarts`` times);
    meanwhile the robot flies its last plan, which is committed and ends in a hover. The
    plan it must continue comes with every call, so nothing promised is lost with it.
    """

    def __init__(self, fleet_path: str, robot_id: str, *, start_timeout_s: float = 120.0,
                 max_restarts: int = 5) -> None:
        self.fleet_path = fleet_path
        self.robot_id = robot_id
        self.start_timeout_s = start_timeout_s
        self.restarts_left = max_restarts
        self._seq = 0
        self._start()

    def _start(self) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, self.fleet_path, self.robot_id),
                                        name=f"planning-{self.robot_id}", daemon=True)
        self._process.start()
        child.close()
        kind, _, value = self._receive(self.start_timeout_s)
        if kind != "ready":
            self.close()
            raise WorkerError(f"the planning worker could not start: {value}")
        self.pid = value

    def _receive(self, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while not self._conn.poll(0.05):
            if not self._process.is_alive():
                raise WorkerError(f"the planning worker exited (code {self._process.exitcode})")
            if time.monotonic() > deadline:
                raise WorkerError(f"the planning worker did not answer within {timeout_s:.1f} s")
        try:
            return self._conn.recv()
        except (EOFError, OSError) as exc:
            self._abandon()
            raise WorkerError(f"the planning worker's pipe broke: {exc}") from None

    def _abandon(self) -> None:
        """A broken pipe: make sure that worker is gone, so the next call starts a new one."""
        if self._process.is_alive():
            self._process.kill()
        self._process.join(timeout=2.0)

    def __call__(self, inputs: PlanningInputs, timeout_s: float = 2.0) -> PlanningOutputs:
        if not self._process.is_alive():
            if self.restarts_left <= 0:
                raise WorkerError(f"the planning worker died (code {self._process.exitcode}) too often")
            self.restarts_left -= 1
            log.error("the planning worker died (code %s): starting a new one", self._process.exitcode)
            self._conn.close()
            self._start()
        self._seq += 1
        try:
            self._conn.send((self._seq, inputs))
        except (BrokenPipeError, OSError) as exc:
            self._abandon()
            raise WorkerError(f"the planning worker's pipe broke: {exc}") from None
        deadline = time.monotonic() + timeout_s
        while True:
            kind, seq, value = self._receive(max(0.0, deadline - time.monotonic()))
            if seq == self._seq:
                break  # older answers (of cycles we gave up on) are dropped
        if kind != "ok":
            raise WorkerError(f"planning cycle failed in the worker: {value}")
        return value

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self._process.join(timeout=2.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout=2.0)
        self._conn.close()
