"""The commitment protocol's bookkeeping: where a new plan must start and what it promises.

Rule 1 (docs/design.md section 4). Plan k, published at ``s_k``, is a promise on
``[s_k, s_k + H_c]``. The next plan copies the previous one up to that
promise's end ``c`` and searches only from ``(p(c), c)`` on; its own promise
runs to ``max(c, t_now + H_c)`` (promises never shrink).

Grid rhythm. The previous plan sits on lattice nodes at
``node_time + k * dt``. Usually ``c`` falls mid-segment; the search's first
layer then ends at the previous plan's next node time, so the robot keeps
moving at full speed across replans instead of paying a full step from
mid-edge every cycle (which would make it creep towards that node forever).

Rule 5. When no new plan exists, the robot flies the committed part and holds
where it ends (:func:`hold_trajectory`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scaffold_agents.robot.planner.problem import Plan
from scaffold_agents.robot.planner.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class Splice:
    t0: float  # absolute time the search starts: the end of the kept commitment (or t_now)
    p0: np.ndarray  # the reference there
    first_step: float  # duration of the search's first layer (<= dt)
    p_first: np.ndarray | None  # the previous plan's node at t0 + first_step, when continuing mid-edge
    prefix: Trajectory  # the kept committed part on [t_now, t0] (one sample when empty)
    promised_until: float  # the commitment already made (>= t_now)


def splice(previous: Plan | None, t_now: float, position: np.ndarray, dt: float) -> Splice:
    """Where this cycle's search starts, given the plan the robot is flying."""
    if previous is None:
        p0 = np.asarray(position, dtype=np.float64).copy()
        return Splice(t_now, p0, dt, None, Trajectory.hover(t_now, p0), t_now)
    trajectory = previous.trajectory
    t0 = max(t_now, float(previous.committed_until))
    p0 = trajectory.position_at(t0)
    prefix = trajectory.between(t_now, t0) if t0 > t_now + 1e-9 else Trajectory.hover(t_now, p0)
    first_step, p_first = dt, None
    on_rhythm = previous.node_time is not None and previous.node_dt is not None and abs(previous.node_dt - dt) < 1e-9
    if on_rhythm and previous.node_time is not None and t0 < trajectory.end_time - 1e-9:
        k = np.ceil((t0 - previous.node_time) / dt - 1e-6)
        t_next = previous.node_time + max(k, 0.0) * dt
        if t_next - t0 > 1e-6:
            first_step = float(t_next - t0)
            p_first = trajectory.position_at(t_next)
    return Splice(t0, p0, first_step, p_first, prefix, max(t_now, float(previous.committed_until)))


def commitment_end(promised_until: float, t_now: float, commit_horizon_s: float) -> float:
    return max(promised_until, t_now + commit_horizon_s)


def hold_trajectory(s: Splice) -> Trajectory:
    """Rule 5: the kept committed part, then a hover where it ends."""
    return s.prefix
