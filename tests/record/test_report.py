"""The report on synthetic runs whose every number is known (tests/record/scenario.py)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from scaffold_agents.errors import UserError
from scaffold_agents.record.report import write_report
from tests.record.scenario import Flight, Scenario, Walk


def bend(*windows):
    """Truth offsets: each window is (t_from, t_to, axis, amount)."""
    def apply(t, xyz):
        xyz = xyz.copy()
        for lo, hi, axis, amount in windows:
            xyz[(t >= lo) & (t < hi), axis] += amount
        return xyz
    return apply


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("clean")
    Scenario(
        flights=[Flight("cf1", (1, 2, 0), (9, 2, 0)), Flight("cf2", (9, 4, 0), (1, 4, 0), t_on=2.0, speed=0.8)],
        walks=[Walk("h1", (5, 7.5), (5, 6.5))], duration_s=18.0,
        obstacles=[{"name": "box", "min": (4, 0.2, 0), "max": (6, 1.0, 3)}],
    ).write(run_dir)
    return run_dir, write_report(run_dir)


@pytest.fixture(scope="module")
def bad_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("bad")
    Scenario(
        # Head-on on nearly the same line: they pass 0.15 m apart (contact below 0.2) at t = 7.
        flights=[Flight("cf1", (1, 2, 0), (9, 2, 0)), Flight("cf2", (9, 2.15, 0), (1, 2.15, 0))],
        # cf1 passes h1 0.25 m away (contact below 0.35); cf2 passes it 0.4 m away.
        walks=[Walk("h1", (3, 1.75), (3, 1.75))], duration_s=16.0,
        # cf1 clears the box by 0.05 m, except where the truth dips 0.1 m towards it, twice.
        obstacles=[{"name": "box", "min": (4.5, 0.5, 0), "max": (5.5, 1.85, 3)}],
        bend={"cf1": bend((6.55, 6.7, 1, -0.1), (7.3, 7.45, 1, -0.1)),
              # cf2 rises 0.3 m above its plan (TEB 0.15) once in flight, and drifts on the floor before takeoff.
              "cf2": bend((9.0, 9.5, 2, 0.3), (0.0, 0.9, 0, 0.5))},
        # cf1 replans 0.2 m higher at t = 8 and follows the new plan; the recorder gets it 0.5 s late.
        shifted_plans={"cf1": [(8.0, (0.0, 0.0, 0.2))]}, plan_delay_s=0.5,
    ).write(run_dir)
    return run_dir, write_report(run_dir)


REQUIRED = ("robots", "robots_at_goal", "collisions", "min_sep_robot_robot_m", "min_sep_robot_human_m",
            "teb_violations", "mission_time_s", "plan_ms_p50", "plan_ms_p99", "predict_ms_p50", "predict_ms_p99",
            "replan_hz_min", "message_age_ms_p99")


def test_clean_run_scores_clean(clean_run):
    run_dir, metrics = clean_run
    assert set(REQUIRED) <= set(metrics)
    assert metrics["collisions"] == {"robot_robot": 0, "robot_human": 0, "robot_static": 0}
    assert metrics["teb_violations"] == 0
    assert metrics["robots"] == 2 and metrics["robots_at_goal"] == 2 and metrics["robots_reporting_goal"] == 2
    # They cross x = 5.4 at t = 7.5, 2 m apart in y; cf2 passes the human 2.5 m away.
    assert metrics["min_sep_robot_robot_m"] == pytest.approx(2.0, abs=0.02)
    assert metrics["min_sep_robot_human_m"] == pytest.approx(2.5, abs=1e-6)
    assert metrics["min_clearance_robot_static_m"] == pytest.approx(0.9, abs=1e-6)
    # First airborne sample: cf1 at t = 1.1 (z > 0.05 m). Last arrival: cf2 within 0.15 m + TEB 0.2 m of
    # its goal, 0.35 m before its cruise ends at t = 4 + 8 / 0.8 = 14, i.e. t = 13.5625.
    assert metrics["mission_time_s"] == pytest.approx(13.5625 - 1.1, abs=0.025)
    assert metrics["per_robot"]["cf2"]["landed_t"] - 1_700_000_000 == pytest.approx(16.0, abs=0.025)
    assert metrics["mission_time_with_landing_s"] == pytest.approx(16.0 - 1.1, abs=0.03)
    assert metrics["plan_ms_p50"] == 22.0 and metrics["plan_ms_p99"] == pytest.approx(24.0, abs=0.01)
    assert metrics["predict_ms_p50"] == metrics["predict_ms_p99"] == 5.0
    assert metrics["replan_hz_min"] == 12.0 and metrics["message_age_ms_p99"] == 3.0
    assert metrics["rejected_messages"] == {"schema": 2}
    assert metrics["notes"] == []
    assert json.loads((run_dir / "metrics.json").read_text()) == metrics



def test_replanning_rate_comes_from_the_plans(clean_run):
    _, metrics = clean_run
    # The scenario replans once a second against the fleet's 10 Hz: between cf2's take-off (t = 2.1)
    # and arrival (13.56) it published at t = 3, 4, ..., 13: 10 gaps of one second, 9 cycles missed each.
    cf2 = metrics["per_robot"]["cf2"]
    assert cf2["replan_hz_mean"] == pytest.approx(1.0)
    assert cf2["planning_cycles_missed"] == 10 * 9
    assert metrics["replan_hz_mean_min"] <= 1.0
    assert metrics["planning_cycles_missed"] >= cf2["planning_cycles_missed"]

def test_figures_are_written(clean_run):
    run_dir, metrics = clean_run
    assert set(metrics["figures"]) >= {"paths.png", "separations.png", "beta.png"}
    for name in metrics["figures"]:
        assert (run_dir / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The prediction snapshot either exists or the notes say why not.
    assert "prediction.png" in metrics["figures"] or any("prediction.png" in n for n in metrics["notes"])


def test_bad_run_finds_every_constructed_event(bad_run):
    _, metrics = bad_run
    assert metrics["collisions"] == {"robot_robot": 1, "robot_human": 1, "robot_static": 2}
    assert metrics["min_sep_robot_robot_m"] == pytest.approx(0.15, abs=1e-6)
    assert metrics["min_sep_robot_human_m"] == pytest.approx(0.25, abs=1e-6)
    assert metrics["min_clearance_robot_static_m"] == pytest.approx(-0.05, abs=1e-6)
    cf1, cf2 = metrics["per_robot"]["cf1"], metrics["per_robot"]["cf2"]
    assert cf1["collisions_with"] == {"cf2": 1, "h1": 1, "box": 2}
    # Only cf2's excursion in flight is a violation: not its drift on the floor, not cf1's replan
    # (judged by the plan made at t = 8, although it was received at 8.5).
    assert metrics["teb_violations"] == 1 and cf1["teb_violations"] == 0 and cf2["teb_violations"] == 1
    (start, end), = cf2["teb_violation_spans"]
    assert start - 1_700_000_000 == pytest.approx(9.0, abs=0.021) and end - 1_700_000_000 == pytest.approx(9.48, abs=0.021)
    assert cf2["teb_max_excess_m"] == pytest.approx(0.15, abs=1e-6)


@pytest.mark.process
def test_report_cli_prints_metrics_json_last(clean_run, tmp_path):
    run_dir, metrics = clean_run
    result = subprocess.run([sys.executable, "-m", "scaffold_agents.cli", "report", str(run_dir), "--json",
                             "--no-figures"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout.strip().splitlines()[-1])
    assert printed["collisions"] == metrics["collisions"] and printed["mission_time_s"] == metrics["mission_time_s"]
    assert "robots at goal: 2/2" in result.stderr
    missing = subprocess.run([sys.executable, "-m", "scaffold_agents.cli", "report", str(tmp_path)],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "no flight log" in missing.stderr and "Traceback" not in missing.stderr


def test_a_run_without_truth_still_reports(tmp_path):
    Scenario(flights=[Flight("cf1", (1, 2, 0), (9, 2, 0))], walks=[], duration_s=4.0).write(tmp_path)
    from scaffold_agents.record.mcap_log import LOG_NAME, LogWriter, read_log
    from scaffold_agents.runtime import keys, wire

    records = [r for r in read_log(tmp_path / LOG_NAME) if "truth" not in r.topic and r.topic.startswith("scaffold/")]
    with LogWriter(tmp_path / LOG_NAME) as writer:
        for r in records:
            key = keys.parse(r.topic)
            writer.write_message(r.topic, key.message_type.model_validate(json.loads(r.data)), r.log_time)
    metrics = write_report(tmp_path)
    assert metrics["robots_at_goal"] == 0 and metrics["mission_time_s"] is None
    assert metrics["collisions"] == {"robot_robot": None, "robot_human": None, "robot_static": None}
    assert metrics["teb_violations"] is None
    assert any("no ground truth" in note for note in metrics["notes"])
    assert metrics["plan_ms_p50"] is not None


def test_humans_missing_from_truth_are_not_scored_as_safe(tmp_path):
    scenario = Scenario(flights=[Flight("cf1", (1, 2, 0), (9, 2, 0))], walks=[Walk("h1", (3, 2.1), (3, 2.1))],
                        duration_s=14.0)
    scenario.write(tmp_path)
    assert write_report(tmp_path, figures=False)["collisions"]["robot_human"] == 1  # cf1 flies through h1
    from scaffold_agents.record.mcap_log import LOG_NAME, LogWriter, read_log
    from scaffold_agents.runtime import keys, wire

    records = list(read_log(tmp_path / LOG_NAME))
    with LogWriter(tmp_path / LOG_NAME) as writer:
        for r in records:
            if not r.topic.startswith("scaffold/"):
                continue
            message = keys.parse(r.topic).message_type.model_validate(json.loads(r.data))
            if isinstance(message, wire.Truth):  # a lab that leaves the humans out of its truth
                message = wire.Truth(t=message.t, ids=message.ids[:1], kinds=message.kinds[:1],
                                     positions=message.positions[:1], velocities=message.velocities[:1],
                                     radii=message.radii[:1], motors_on=message.motors_on[:1])
            writer.write_message(r.topic, message, r.log_time)
    metrics = write_report(tmp_path, figures=False)
    assert metrics["collisions"] == {"robot_robot": 0, "robot_human": None, "robot_static": 0}
    assert any("ground truth has none" in note for note in metrics["notes"])


def test_not_a_run_folder(tmp_path):
    with pytest.raises(UserError, match="no flight log"):
        write_report(tmp_path)


@pytest.mark.parametrize("fleet_goal, near", [((9.0, 2.0), True), ((8.0, 4.2), False)])
def test_a_robot_down_within_the_landing_radius_of_its_goal_landed_near_it_not_at_it(tmp_path, fleet_goal, near):
    # The flight lands at (8, 2); the fleet's goal is 1.0 m from there (within the 1.5 m radius) or
    # 2.2 m (past the radius plus the arrival allowance, goal tolerance and TEB).
    Scenario(flights=[Flight("cf1", (1, 2, 0), (8, 2, 0))], walks=[], duration_s=16.0).write(tmp_path)
    fleet = tmp_path / "fleet.toml"
    x, y = fleet_goal
    fleet.write_text(fleet.read_text().replace("goal = [8, 2, 0]", f"goal = [{x}, {y}, 0]"))
    metrics = write_report(tmp_path)
    assert metrics["robots_at_goal"] == 0
    assert metrics["per_robot"]["cf1"]["landed_near_goal"] is near
    assert metrics["robots_landed_near_goal"] == int(near)
