"""Shared fixtures: the paper's robot type and its FaSTrack solution, computed once per session."""

from __future__ import annotations

import pytest

from scaffold_agents.robot.fastrack.controller import ActuatorMap
from scaffold_agents.robot.fastrack.params import FastrackParams
from scaffold_agents.robot.teb_cache import load_or_compute
from scaffold_agents.runtime.config import load_fleet
from tests.conftest import ROOT


@pytest.fixture(scope="session")
def paper_robot_type():
    return load_fleet(ROOT / "deploy" / "paper.toml").robot_types["crazyflie"]


@pytest.fixture(scope="session")
def paper_params(paper_robot_type) -> FastrackParams:
    return FastrackParams.from_robot_type(paper_robot_type)


@pytest.fixture(scope="session")
def session_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fastrack-session-cache")


@pytest.fixture(scope="session")
def paper_solution(paper_params, paper_robot_type, session_cache):
    return load_or_compute(paper_params, cache_dir=session_cache, margin_m=paper_robot_type.teb_margin_m)


@pytest.fixture(scope="session")
def paper_actuator(paper_robot_type) -> ActuatorMap:
    return ActuatorMap.from_robot_type(paper_robot_type)
