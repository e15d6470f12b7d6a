"""cpu_seconds reads another process's CPU time from /proc: it agrees with what the process says of itself."""

from __future__ import annotations

import os
import time

from scaffold_agents.runtime.process_stats import cpu_seconds


def test_cpu_seconds_of_this_process_matches_its_own_clock():
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:  # burn some CPU so the figure is not near zero
        pass
    before, measured, after = time.process_time(), cpu_seconds(os.getpid()), time.process_time()
    tick = 1.0 / os.sysconf("SC_CLK_TCK")
    assert before - 2 * tick <= measured <= after + 2 * tick
    assert measured >= 0.3 - 2 * tick
