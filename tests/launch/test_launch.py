"""``scaffold launch`` end to end on the pair scenario: real processes, the real cflib, a run folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from scaffold_agents.launch.child import processes_matching
from scaffold_agents.record.mcap_log import topics_in
from scaffold_agents.robot.process import REALTIME_PRIORITY_TRACKING
from tests.fleets import shortened_pair
from tests.punctuality import PunctualityProbe

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions


def _leftovers(marker: str) -> list[str]:
    return [f"{pid}: {cmdline}" for pid, cmdline in processes_matching(marker)]


def _launch(tmp_path: Path, *flags: str, timeout_s: float = 120) -> tuple[dict, Path]:
    fleet = shortened_pair(tmp_path)
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "scaffold_agents.cli", "launch", "--fleet", str(fleet), "--out", str(out),
         "--timeout", str(timeout_s), "--json", *flags],
        capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL,
    )
    assert proc.stdout.strip(), proc.stderr[-3000:]
    metrics = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not _leftovers(str(tmp_path)), "processes left behind"
    return metrics, out


def test_pair_flies_crosses_and_lands(tmp_path):
    # The machine's own punctuality, measured beside the launch at the tracking loop's priority
    # and period: the loop is judged on what it adds (tests/punctuality.py says why).
    with PunctualityProbe(0.010, priority=REALTIME_PRIORITY_TRACKING) as probe:
        metrics, out = _launch(tmp_path)
    machine = probe.result
    timing = {k: metrics[k] for k in ("replan_hz_min", "replan_hz_mean_min", "planning_cycles_missed",
                                      "tracking_period_p99_ms_max", "tracking_period_max_ms")}
    assert metrics["outcome"] == "completed", metrics
    assert metrics["robots_at_goal"] == 2
    assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}
    assert metrics["teb_violations"] == 0, (metrics["per_robot"], machine)
    # On a punctual machine at most one cycle lost per 2 s of each robot's flight, counted from the plans'
    # own stamps (gaps over 1.5 periods), and the rate over the flight within 5 % of nominal.
    # Not the statuses' 2 s window rate: that estimate scatters with the wake-up jitter of its
    # end points (record/report.py), and a flight that lost no cycle showed 9.28 Hz in its worst
    # window (CI, 2026-12-21). On a disturbed machine (the host stealing a quarter of the CPU,
    # docs/results.md) the planning workers, at normal priority on a saturated machine, lose
    # cycles too: 7.7 Hz in the worst window and 8.6 Hz over the flight were measured so. There
    # the planner must keep going at no less than half its rate in any window and three quarters
    # over the flight (a planner that stalls, or whose cycle outgrows the period, fails).
    if machine.disturbed:
        assert metrics["replan_hz_min"] >= 5.0 and metrics["replan_hz_mean_min"] >= 7.5, (timing, machine)
    else:
        assert metrics["replan_hz_mean_min"] >= 9.5, (timing, machine)
        flight_s = len(metrics["per_robot"]) * metrics["mission_time_s"]  # the count is the robots' sum
        assert metrics["planning_cycles_missed"] <= flight_s / 2.0, (timing, machine)
    # Two threads at one priority suffer the same kind of stalls but not the same ones: their
    # worst-window p99s scatter (tracking 15.6 ms over nominal against the probe's 12.7 once,
    # steal 16 %), so the machine's part is allowed half again; on a quiet machine it is ~0.
    assert metrics["tracking_period_p99_ms_max"] <= \
        metrics["tracking_period_ms_nominal"] + 2.0 + 1.5 * machine.excess_ms, (timing, machine)
    assert (out / "metrics.json").exists() and (out / "log.mcap").exists()
    assert {p.name for p in out.glob("*.png")} >= {"paths.png", "separations.png"}
    # Foxglove opens the log in 3D (its own schemas beside the fleet's), and the report animates the run.
    assert "foxglove.SceneUpdate" in set(topics_in(out / "log.mcap").values())
    assert metrics["replay"] == "replay.gif" and (out / "replay.gif").read_bytes()[:6] == b"GIF89a"


def test_pair_with_200ms_delay_stays_safe_and_ages_show_it(tmp_path):
    # What must hold under delay is safety (the bar); whether both robots also finish
    # within the minute is reported in metrics.json, not required here.
    metrics, _ = _launch(tmp_path, "--delay", "200", "--jitter", "50", timeout_s=60)
    assert metrics["outcome"] in ("completed", "timeout"), metrics
    assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}
    assert metrics["teb_violations"] == 0
    assert all(r["takeoff_t"] is not None for r in metrics["per_robot"].values())
    ages = metrics["message_age_ms_p99_by_source"]
    # mocap crosses one delayed link, a peer's plan two (its sender's and ours).
    assert ages["mocap"] >= 150
    assert min(ages[r] for r in ("cf1", "cf2")) >= 300
