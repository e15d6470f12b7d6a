"""The planning worker: same answers as the in-process cycle, and it survives being killed."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest

from scaffold_agents.robot.blocks import build_planning_cycle
from scaffold_agents.robot.planning import OwnPose, PlanningInputs
from scaffold_agents.robot.planning_worker import PlanningWorker, WorkerError
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.realtime import BACKGROUND_NICENESS, make_realtime, realtime_allowed
from tests.fleets import ROOT

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions

PAIR = ROOT / "deploy" / "pair.toml"


def _inputs(t: float, previous=None) -> PlanningInputs:
    walk = [(t - 1.0 + 0.05 * k, 4.0, 0.5 + 0.055 * k) for k in range(20)]
    return PlanningInputs(t_now=t, mode="flying", wants_flight=True, goal=(7.0, 5.0, 0.0),
                          pose=OwnPose(t - 0.01, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)), pose_age_s=0.01,
                          observations={"h1": walk}, previous=previous)


def test_worker_matches_the_in_process_cycle_and_restarts_after_a_kill():
    fleet = load_fleet(PAIR)
    local = build_planning_cycle(fleet, "cf1")
    worker = PlanningWorker(str(PAIR), "cf1")
    try:
        t = 1.8e9
        here, there = local.run(_inputs(t)), worker(_inputs(t), timeout_s=30)
        assert here.status == there.status == "ok"
        np.testing.assert_allclose(here.plan.trajectory.positions, there.plan.trajectory.positions)
        first_pid = worker.pid
        # Without real-time loops, below them: a busy machine then delays plans (held safely), not control
        # ticks. With them, at the parent's share: a niced search would only plan late.
        assert (os.getpriority(os.PRIO_PROCESS, first_pid) >= BACKGROUND_NICENESS) == (not realtime_allowed())
        os.kill(first_pid, signal.SIGKILL)
        try:
            worker(_inputs(t + 0.1, there.plan), timeout_s=30)
        except WorkerError:
            pass  # the cycle in flight when it died may be lost
        again = worker(_inputs(t + 0.2, there.plan), timeout_s=60)
        assert worker.pid != first_pid
        assert (os.getpriority(os.PRIO_PROCESS, worker.pid) >= BACKGROUND_NICENESS) == (not realtime_allowed())
        # The new worker continues the plan its predecessor published: same committed part.
        committed = there.plan.committed_until
        ts = np.linspace(t + 0.2, committed, 20)
        np.testing.assert_allclose(again.plan.trajectory.position_at(ts), there.plan.trajectory.position_at(ts),
                                   atol=1e-9)
    finally:
        worker.close()


def _policy(pid: int) -> int:
    # /proc/<pid>/stat field 41 (after the command name in parentheses): the scheduling policy.
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        return int(f.read().rsplit(")", 1)[1].split()[38])


def test_a_worker_started_from_a_real_time_thread_plans_at_normal_priority():
    box = {}

    def start_worker():
        # As in scaffold robot: the planning loop's thread runs at real-time priority and restarts the worker.
        if not make_realtime("test thread", priority=5):
            box["skip"] = True
            return
        box["worker"] = PlanningWorker(str(PAIR), "cf1")

    thread = threading.Thread(target=start_worker)
    thread.start()
    thread.join(timeout=120)
    if box.get("skip"):
        pytest.skip("SCHED_FIFO is not allowed here (needs root or CAP_SYS_NICE)")
    worker = box["worker"]
    try:
        assert _policy(os.getpid()) == os.SCHED_OTHER  # only that thread was made real-time
        assert _policy(worker.pid) == os.SCHED_OTHER
    finally:
        worker.close()
