from pathlib import Path

import pytest

from scaffold_agents.cli import main
from scaffold_agents.runtime.config import ConfigError, load_fleet, parse_fleet

ROOT = Path(__file__).resolve().parents[2]

MINIMAL = """
[arena]
min = [0, 0, 0]
max = [10, 8, 3]

[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:19850"
start = [1, 1, 0]
goal = [9, 7, 0]
"""


def test_shipped_fleets_load():
    paper = load_fleet(ROOT / "deploy" / "paper.toml")
    assert (len(paper.robots), len(paper.humans)) == (5, 10)
    assert paper.arena.max[0] - paper.arena.min[0] == 25 and paper.arena.max[1] - paper.arena.min[1] == 20
    assert paper.prediction.grid_resolution_m == 0.25 and paper.prediction.horizon_s == 2.0
    pair = load_fleet(ROOT / "deploy" / "pair.toml")
    assert (len(pair.robots), len(pair.humans)) == (2, 2)


def test_every_shipped_fleet_file_validates():
    for path in sorted((ROOT / "deploy").glob("*.toml")):
        load_fleet(path)


def test_minimal_fleet_gets_defaults():
    fleet = parse_fleet(MINIMAL)
    assert fleet.name == "lab"
    assert fleet.robot_type("cf1").planner_speed_mps > 0
    assert fleet.robot("cf1").udp_port == 19850
    assert len(fleet.candidate_goals()) == 4


@pytest.mark.parametrize(
    "mutation, expected",
    [
        (lambda t: t.replace("[10, 8, 3]", "[10, 8]"), "arena.max"),
        (lambda t: t.replace('id = "cf1"', 'id = "1cf"'), "robots[0].id"),
        (lambda t: t.replace("goal = [9, 7, 0]", "goal = [19, 7, 0]"), "robots[0].goal"),
        (lambda t: t.replace("udp://127.0.0.1:19850", "udp://nowhere"), "robots[0].uri"),
        (lambda t: t.replace("priority = 0", "priority = -1"), "robots[0].priority"),
        (lambda t: t + "\n[planner]\nresolutoin_m = 0.5\n", "planner.resolutoin_m: unknown field"),
        (lambda t: t + "\n[safety]\np_th = 1.5\n", "safety.p_th"),
        (lambda t: t + "\n[timing]\ncommit_horizon_s = 0.05\n", "commit_horizon_s"),
        (lambda t: t + "\n[[robots]]\nid='cf1'\npriority=1\nuri='udp://127.0.0.1:1'\nstart=[2,2,0]\ngoal=[3,3,0]\n",
         "'cf1' appears twice"),
        (lambda t: t + "\n[[obstacles]]\nname='wall'\nmin=[0,0,0]\nmax=[2,2,3]\n", "inside obstacle 'wall'"),
        (lambda t: t + "\n[robot_types.crazyflie]\nmax_tilt_rad = 0.001\n", "control authority"),
        (lambda t: t.replace("[arena]", "[arena"), "not valid TOML"),
        (lambda t: t.replace("min = [0, 0, 0]", "min = [0, 'a', 0]"), "arena.min[1]"),
        (lambda t: t + "\n[prediction]\nhorizon_s = 2.05\n", "whole number"),
    ],
)
def test_bad_fleet_names_the_field(mutation, expected):
    with pytest.raises(ConfigError) as info:
        parse_fleet(mutation(MINIMAL), "test.toml")
    message = str(info.value)
    assert message.startswith("fleet file test.toml:")
    assert expected in message
    assert "\n" not in message


def test_check_config_command(tmp_path, capsys):
    good = tmp_path / "good.toml"
    good.write_text(MINIMAL)
    assert main(["check-config", str(good)]) == 0
    assert "1 robots" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(MINIMAL.replace("priority = 0", "priority = 'high'"))
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "robots[0].priority" in err and "Traceback" not in err
    assert main(["check-config", str(tmp_path / "missing.toml")]) == 2
    assert "no such file" in capsys.readouterr().err
