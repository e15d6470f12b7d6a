"""A bench's child OS processes (Linux): their CPU time so far, and stopping one's process group."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, in seconds (``/proc/<pid>/stat``)."""
    # The command name in field 2 may hold spaces or ")": split after its last ")".
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stop_group(proc: subprocess.Popen, signum: int, timeout_s: float) -> None:
    """``signum`` to the process group of ``proc`` (started with ``start_new_session``) unless it has exited;
    SIGKILL to the group if it is still running ``timeout_s`` later."""
    if proc.poll() is None:
        os.killpg(proc.pid, signum)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
