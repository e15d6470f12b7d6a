"""Real-time scheduling for the loops that must wake on time (a robot's tracking loop, the lab's physics)."""

from __future__ import annotations

import logging
import os

log = logging.getLogger("scaffold.realtime")

# Below a robot's tracking loop (10), above everything at normal priority: the robot's other
# threads (zenoh's, cflib's, its planning loop) and the zenoh router.
COMMS_PRIORITY = 5

# The niceness a robot's planning worker takes when the robot's loops cannot have real-time
# scheduling (no root or CAP_SYS_NICE: a laptop, a container). There the tracking loop competes
# with every process at the same weight; on a loaded two-core machine the 100 Hz loops ran at
# 25 Hz (p99 period 40-57 ms) and the drones left their TEBs. At niceness 10 a worker weighs a
# tenth of a normal thread: a late plan is held safely (rule 5), a late control tick is not.
# Where the loops are real-time they need no such help, and a niced search only plans late.
BACKGROUND_NICENESS = 10


def make_realtime(name: str, priority: int = 10) -> bool:
    """Give the calling thread SCHED_FIFO if the OS lets us (root or CAP_SYS_NICE); else leave it.

    Returns whether it worked. A busy machine then delays everything but these loops.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        log.warning("%s at normal priority (%s): on a busy machine it will wake late; run as root or with "
                    "CAP_SYS_NICE (docs/deploy.md)", name, exc)
        return False
    log.info("%s runs at real-time priority (SCHED_FIFO %d)", name, priority)
    return True


def realtime_allowed() -> bool:
    """Whether this process may take SCHED_FIFO (tried on the calling thread, then put back)."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, policy, param)
    except (PermissionError, OSError, AttributeError):
        return False
    return True


def make_background() -> None:
    """Lower the calling process's CPU share to ``BACKGROUND_NICENESS`` (raising niceness is always allowed)."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, max(os.getpriority(os.PRIO_PROCESS, 0), BACKGROUND_NICENESS))
    except (PermissionError, OSError, AttributeError) as exc:
        log.info("could not lower this process's priority (%s)", exc)


def make_normal() -> None:
    """Put the calling thread back on the normal time-sharing policy (always allowed).

    For a process started from a real-time thread: it inherits SCHED_FIFO, and heavy
    work at that priority would starve everything else on its core.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError, AttributeError):
        pass
