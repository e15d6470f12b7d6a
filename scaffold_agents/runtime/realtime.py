"""Real-time scheduling for the loops that must wake on time (a robot's tracking loop, the lab's physics)."""

from __future__ import annotations

import logging
import os

log = logging.getLogger("scaffold.realtime")

# Below a robot's tracking loop (10), above everything at normal priority: the robot's other
# threads (zenoh's, cflib's, its planning loop) and the zenoh router.
COMMS_PRIORITY = 5


def make_realtime(name: str, priority: int = 10) -> bool:
    """Give the calling thread SCHED_FIFO if the OS lets us (root or CAP_SYS_NICE); else leave it.

    Returns whether it worked. A busy machine then delays everything but these loops.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        log.info("%s at normal priority (%s)", name, exc)
        return False
    log.info("%s runs at real-time priority (SCHED_FIFO %d)", name, priority)
    return True


def make_normal() -> None:
    """Put the calling thread back on the normal time-sharing policy (always allowed).

    For a process started from a real-time thread: it inherits SCHED_FIFO, and heavy
    work at that priority would starve everything else on its core.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError, AttributeError):
        pass
