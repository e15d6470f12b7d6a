"""The fast-time harness against the reference: real OS processes (``scaffold launch``) on the same fleet.

Same fleet file (deploy/pair.toml: two robots crossing, two walkers), one
real-process run and two harness episodes (the file's own humans, two seeds
of the network and loop phases). They must agree on the outcome (the mission
ends, both robots at their goals, no contact of any kind, no TEB violation)
and on the metrics within what two runs of the same system can differ by:
mission time within 25 %, the robots' closest approach to each other and to
the humans within 0.6 m. The real path's timing is wall-clock and load
dependent, so exact equality is not expected (docs/results.md has the numbers
of more episodes).
"""

from __future__ import annotations

import json
import subprocess
import sys

from scaffold_agents.eval.episode import EpisodeOptions, run_episode
from scaffold_agents.eval.scenario import episode
from scaffold_agents.runtime.config import load_fleet
from tests.fleets import localized_fleet


def test_harness_agrees_with_real_processes_on_the_pair(tmp_path):
    fleet_path = localized_fleet("pair", tmp_path)
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "scaffold_agents.cli", "launch", "--fleet", str(fleet_path), "--out", str(out),
         "--timeout", "120", "--json"],
        capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL,
    )
    assert proc.stdout.strip(), proc.stderr[-3000:]
    real = json.loads(proc.stdout.strip().splitlines()[-1])
    assert real["outcome"] == "completed", real

    fleet = load_fleet(fleet_path)
    harness = [run_episode(episode(fleet, seed, humans="file").fleet, seed, EpisodeOptions()).metrics for seed in (0, 1)]
    for metrics in [real, *harness]:
        assert metrics["robots_at_goal"] == 2
        assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}
        assert metrics["teb_violations"] == 0
    for metrics in harness:
        assert metrics["outcome"] == "completed"
        assert abs(metrics["mission_time_s"] - real["mission_time_s"]) <= 0.25 * real["mission_time_s"], \
            (metrics["mission_time_s"], real["mission_time_s"])
        for key in ("min_sep_robot_robot_m", "min_sep_robot_human_m"):
            assert abs(metrics[key] - real[key]) <= 0.6, (key, metrics[key], real[key])
