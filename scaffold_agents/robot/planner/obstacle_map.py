"""One planning cycle's obstacle map, as flat arrays the numba search reads.

Static part: the arena and the boxes, grown by the own half-widths
(:class:`~.lattice.StaticMap`, cached per TEB). Moving part: every peer's
:class:`~.peer_model.MovingBox` es, packed into one breakpoint table with
offsets, times relative to the cycle's ``t_now`` (absolute Unix seconds lose
precision in interval arithmetic). Human risk is not here: it is sampled only
inside the prediction window, see :mod:`.human_window`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from scaffold_agents.robot.planner.peer_model import MovingBox

FAR = 1e18  # stands for +-infinity in the kernels


class ObstacleArrays(NamedTuple):
    """The moving obstacles as the numba kernels read them: one argument (numba passes it as a struct)."""

    ts: np.ndarray  # (total,) breakpoint times, relative
    lo: np.ndarray  # (total, 3) lower corners at the breakpoints
    hi: np.ndarray  # (total, 3) upper corners
    start: np.ndarray  # (n,) int64 offset of obstacle o's breakpoints
    n_breaks: np.ndarray  # (n,) int64: how many breakpoints obstacle o has
    ta: np.ndarray  # (n,) valid from (relative)
    tb: np.ndarray  # (n,) valid until (relative)
    H: np.ndarray  # (n, 3) combined half-widths the box is grown by


@dataclass(frozen=True, eq=False)
class MovingObstacles:
    ts: np.ndarray  # (total,) breakpoint times, relative
    lo: np.ndarray  # (total, 3)
    hi: np.ndarray  # (total, 3)
    start: np.ndarray  # (n,) int64 offset of obstacle o's breakpoints
    count: np.ndarray  # (n,) int64
    ta: np.ndarray  # (n,) valid from (relative)
    tb: np.ndarray  # (n,) valid until (relative)
    half_width: np.ndarray  # (n, 3)
    labels: tuple[str, ...]
    # Relative time after which no obstacle changes any more (the map is static from then on).
    t_static: float

    @property
    def n(self) -> int:
        return int(self.ta.shape[0])

    def kernel_args(self) -> ObstacleArrays:
        return ObstacleArrays(self.ts, self.lo, self.hi, self.start, self.count, self.ta, self.tb, self.half_width)


def pack_obstacles(boxes: Sequence[MovingBox], t_ref: float) -> MovingObstacles:
    n = len(boxes)
    counts = np.array([b.times.shape[0] for b in boxes], dtype=np.int64)
    starts = np.zeros(n, dtype=np.int64)
    if n:
        starts[1:] = np.cumsum(counts)[:-1]
    total = int(counts.sum())
    ts = np.zeros(max(total, 1))
    lo = np.zeros((max(total, 1), 3))
    hi = np.zeros((max(total, 1), 3))
    ta = np.zeros(n)
    tb = np.zeros(n)
    half = np.zeros((n, 3))
    t_static = -FAR
    for o, box in enumerate(boxes):
        s = starts[o]
        ts[s : s + counts[o]] = box.times - t_ref
        lo[s : s + counts[o]] = box.lo
        hi[s : s + counts[o]] = box.hi
        ta[o] = -FAR if not np.isfinite(box.valid_from) else box.valid_from - t_ref
        tb[o] = FAR if not np.isfinite(box.valid_until) else box.valid_until - t_ref
        half[o] = box.half_width
        # it changes until its last breakpoint (or appearance), and once more when it disappears
        settles = max(float(ts[s + counts[o] - 1]), ta[o])
        t_static = max(t_static, tb[o] if tb[o] < FAR else settles)
    return MovingObstacles(
        ts, lo, hi, starts, counts, ta, tb, half, tuple(f"{b.kind}:{b.robot_id}" for b in boxes), t_static
    )
