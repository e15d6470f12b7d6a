"""The fast-time harness against the reference: real OS processes (``scaffold launch``) on the same fleet.

Same fleet file (deploy/pair.toml: two robots crossing, two walkers). The real
run's robot processes come up some seconds after the lab (the launcher
prepares the kernels, then cflib connects) while the walkers already walk;
the harness episode starts its robots as late as the real ones did (from the
real run's log) and flies 45 s after that. They must agree on the outcome:
which robots reach their goals, contacts of every kind (none), TEB violations
(none), the robots' closest approach to each other and to the humans within
0.3 m, and, if the mission ends, its time within 25 %.
Both must also bring every robot home (at its goal, or landed next to a pad a
person blocks): until the standing model and the waiting places, both paths
agreed that cf2 stayed hovering next to a walker who stopped by its way.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from scaffold_agents.eval.episode import EpisodeOptions, run_episode
from scaffold_agents.eval.scenario import episode
from scaffold_agents.record.run_data import load_run
from scaffold_agents.runtime.config import load_fleet
from tests.fleets import shortened_pair

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions


def test_harness_agrees_with_real_processes_on_the_pair(tmp_path):
    fleet_path = shortened_pair(tmp_path)
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "scaffold_agents.cli", "launch", "--fleet", str(fleet_path), "--out", str(out),
         "--timeout", "45", "--json"],
        capture_output=True, text=True, timeout=200, stdin=subprocess.DEVNULL,
    )
    assert proc.stdout.strip(), proc.stderr[-3000:]
    real = json.loads(proc.stdout.strip().splitlines()[-1])
    run = load_run(out)
    lab_start = float(run.truth.t[0])
    # Each robot process came up at its own moment (its first status); the harness starts each as late.
    robots_start = {rid: s.t[0] - lab_start for rid, s in run.statuses.items()}
    assert all(0.0 < start < 45.0 for start in robots_start.values()), robots_start

    fleet = load_fleet(fleet_path)
    sim = run_episode(episode(fleet, 0, humans="file").fleet, 0,
                      EpisodeOptions(robots_start_s=robots_start,
                                     max_time_s=min(robots_start.values()) + 45.0)).metrics
    for path, metrics in (("real", real), ("harness", sim)):
        assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}, path
        teb = {r: {k: e.get(k) for k in ("teb_violation_spans", "teb_max_excess_m", "tracking_period_max_ms")}
               for r, e in metrics["per_robot"].items()}
        assert metrics["teb_violations"] == 0, (path, teb)
    assert {r: e["at_goal"] for r, e in sim["per_robot"].items()} == \
           {r: e["at_goal"] for r, e in real["per_robot"].items()}
    for path, metrics in (("real", real), ("harness", sim)):
        home = {r: e["at_goal"] or e["landed_near_goal"] for r, e in metrics["per_robot"].items()}
        assert all(home.values()), (path, home)
    assert (sim["outcome"] == "completed") == (real["outcome"] == "completed"), (sim["outcome"], real["outcome"])
    for key in ("min_sep_robot_robot_m", "min_sep_robot_human_m"):
        assert abs(sim[key] - real[key]) <= 0.3, (key, sim[key], real[key])
    if real["mission_time_s"] is not None:
        assert abs(sim["mission_time_s"] - real["mission_time_s"]) <= 0.25 * real["mission_time_s"]
