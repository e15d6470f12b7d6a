"""Is the truth inside the prediction? Credible sets, coverage and their area.

For a predicted grid ``p_k`` the 95 % credible set is the smallest set of cells
holding at least 95 % of the probability (the cells in decreasing order of
mass until the running sum reaches 0.95; if the window holds less than that,
because mass leaked, every cell with mass). Coverage is the fraction of
predictions whose set contains the cell of the true position at that step's
time; a true position outside the window is a miss. The area is the number
of cells in the set times the cell area.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scaffold_agents.human_pred.predictor import HumanPrediction


def credible_set(occupancy: np.ndarray, mass: float = 0.95) -> np.ndarray:
    """Boolean mask of the smallest set of cells holding ``mass`` of ``occupancy`` (W, W)."""
    flat = np.asarray(occupancy, dtype=np.float64).ravel()
    order = np.argsort(-flat, kind="stable")
    running = np.cumsum(flat[order])
    n = int(np.searchsorted(running, mass * (1.0 - 1e-9)) + 1)
    n = min(n, int(np.count_nonzero(flat)))
    mask = np.zeros(flat.shape, dtype=bool)
    mask[order[:n]] = True
    return mask.reshape(np.shape(occupancy))


def score(prediction: HumanPrediction, step: int, truth_xy: np.ndarray, mass: float = 0.95) -> tuple[bool, float]:
    """(truth inside the credible set of ``step``, area of that set in m^2)."""
    mask = credible_set(prediction.occupancy[step], mass)
    area = float(mask.sum()) * prediction.resolution**2
    a = int(np.floor((truth_xy[0] - prediction.origin[0]) / prediction.resolution))
    b = int(np.floor((truth_xy[1] - prediction.origin[1]) / prediction.resolution))
    inside = 0 <= a < mask.shape[0] and 0 <= b < mask.shape[1] and bool(mask[a, b])
    return inside, area


@dataclass
class CoverageTally:
    """Running coverage and set area at a few look-ahead times."""

    lookaheads_s: tuple[float, ...] = (1.0, 2.0)
    mass: float = 0.95
    hits: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    areas: dict = field(default_factory=dict)

    def add(self, prediction: HumanPrediction, lookahead_s: float, truth_xy: np.ndarray) -> None:
        step = int(round(lookahead_s / prediction.time_step))
        inside, area = score(prediction, step, truth_xy, self.mass)
        self.hits[lookahead_s] = self.hits.get(lookahead_s, 0) + int(inside)
        self.counts[lookahead_s] = self.counts.get(lookahead_s, 0) + 1
        self.areas[lookahead_s] = self.areas.get(lookahead_s, 0.0) + area

    def summary(self) -> dict:
        """``coverage_1s``, ``set_area_1s_m2``, ..., and ``set_area_m2`` (the longest look-ahead)."""
        out: dict = {}
        for lookahead in self.lookaheads_s:
            n = self.counts.get(lookahead, 0)
            tag = f"{lookahead:g}s"
            out[f"coverage_{tag}"] = round(self.hits.get(lookahead, 0) / n, 4) if n else None
            out[f"set_area_{tag}_m2"] = round(self.areas.get(lookahead, 0.0) / n, 3) if n else None
            out[f"n_{tag}"] = n
        longest = f"{max(self.lookaheads_s):g}s"
        out["set_area_m2"] = out[f"set_area_{longest}_m2"]
        return out
