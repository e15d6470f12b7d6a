"""The one Command path's checks (operator/command_cmd.py), which ``scaffold command`` and the console share."""

from __future__ import annotations

import pytest

from scaffold_agents.errors import UserError
from scaffold_agents.operator.command_cmd import check_order, parse_goal
from scaffold_agents.runtime.config import load_fleet
from tests.fleets import ROOT

FLEET = load_fleet(ROOT / "deploy" / "pair.toml")  # arena 8 x 6 x 2.5 m, robots cf1 and cf2


def test_a_good_goto_returns_its_goal_and_other_actions_none():
    assert check_order(FLEET, "cf1", "goto", [1, 2.5, 1.0]) == (1.0, 2.5, 1.0)
    assert check_order(FLEET, "all", "estop", None) is None
    assert parse_goal("1,2.5,0") == (1.0, 2.5, 0.0)


@pytest.mark.parametrize(("target", "action", "goal", "reason"), [
    ("cf3", "land", None, "no robot 'cf3'"),
    ("cf1", "hover", None, "unknown action 'hover'"),
    ("cf1", "goto", None, "goto needs a goal"),
    ("cf1", "land", (1.0, 1.0, 1.0), "goes with goto only"),
    ("cf1", "goto", (8.5, 1.0, 1.0), "outside the arena"),
    ("cf1", "goto", (1.0, 1.0), "three finite numbers"),
    ("cf1", "goto", (1.0, float("nan"), 1.0), "three finite numbers"),
    ("cf1", "goto", (1.0, "1", 1.0), "three finite numbers"),
])
def test_a_bad_order_is_refused_saying_why(target, action, goal, reason):
    with pytest.raises(UserError, match=reason):
        check_order(FLEET, target, action, goal)


@pytest.mark.parametrize("text", ["1,2", "1,2,3,4", "a,b,c", "1,inf,2", ""])
def test_a_bad_goal_text_is_refused(text):
    with pytest.raises(UserError, match="expected three numbers"):
        parse_goal(text)
