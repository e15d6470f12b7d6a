"""A bench's child processes: CPU time from /proc agrees with the process's own clock; stop_group stops them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from scaffold_agents.runtime.child_process import cpu_seconds, stop_group


def test_cpu_seconds_of_this_process_matches_its_own_clock():
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:  # burn some CPU so the figure is not near zero
        pass
    before, measured, after = time.process_time(), cpu_seconds(os.getpid()), time.process_time()
    tick = 1.0 / os.sysconf("SC_CLK_TCK")
    assert before - 2 * tick <= measured <= after + 2 * tick
    assert measured >= 0.3 - 2 * tick


@pytest.mark.process  # starts OS processes
def test_stop_group_signals_then_kills_a_child_that_ignores_it():
    polite = subprocess.Popen(["sleep", "30"], start_new_session=True)
    stubborn = subprocess.Popen(
        [sys.executable, "-c", "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
         "print('ready', flush=True); time.sleep(30)"], stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert stubborn.stdout is not None and stubborn.stdout.readline() == "ready\n"
    try:
        stop_group(polite, signal.SIGTERM, 5.0)
        started = time.monotonic()
        stop_group(stubborn, signal.SIGINT, 0.5)
        assert polite.returncode == -signal.SIGTERM
        assert stubborn.returncode == -signal.SIGKILL and time.monotonic() - started < 5.0
        stop_group(polite, signal.SIGTERM, 5.0)  # already gone: nothing to signal, no error
    finally:
        for proc in (polite, stubborn):
            if proc.poll() is None:
                proc.kill()
