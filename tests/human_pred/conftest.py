"""Shared models for the human-prediction tests (built once per session: they take ~1 s)."""

from __future__ import annotations

from pathlib import Path

import pytest

from scaffold_agents.human_pred.predictor import PredictionModel
from scaffold_agents.robot.block_settings import model_from_fleet
from scaffold_agents.runtime.config import load_fleet

PAPER = Path(__file__).resolve().parents[2] / "deploy" / "paper.toml"

# A 12 x 8 m room with one pillar and three goals: small, so tests are quick.
ROOM_MIN = (0.0, 0.0)
ROOM_MAX = (12.0, 8.0)
PILLAR = ((5.0, 3.0), (7.0, 5.0))
ROOM_GOALS = [(11.5, 6.5), (0.5, 7.5), (6.0, 0.5)]


@pytest.fixture(scope="session")
def room() -> PredictionModel:
    return PredictionModel(ROOM_MIN, ROOM_MAX, [PILLAR], ROOM_GOALS, betas=[0.05, 0.3, 1.0, 3.0, 10.0])


@pytest.fixture(scope="session")
def paper_fleet():
    return load_fleet(PAPER)


@pytest.fixture(scope="session")
def paper(paper_fleet) -> PredictionModel:
    return model_from_fleet(paper_fleet)
