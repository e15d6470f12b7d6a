"""What a planning cycle came to: the kind, as an enum, apart from the free-text detail.

``PlanResult.outcome`` is one of these; ``PlanResult.reason`` reads ``"<value>"`` or
``"<value>: <detail>"`` (the text logged and published), so a consumer that needs the kind
compares the enum and never parses the text.
"""

from __future__ import annotations

from enum import Enum


class PlanOutcome(Enum):
    """The kind of a plan result; the value is how it reads at the head of the reason."""

    # status "ok"
    REACHED_GOAL = "reached goal"
    ASSUMING_MOVE_ON = "reached goal (assuming the humans near the way move on)"
    # status "escape": the priority order gave way, or human risk did
    YIELD = "yield"
    ESCAPE = "escape"
    # status "failed": the search found nothing
    GOAL_UNREACHABLE = "goal_unreachable"
    TIMEOUT = "timeout"
    START_BLOCKED_BY_PEER = "start_blocked_by_peer"
    ESCAPE_BLOCKED = "escape_blocked"
    # status "failed": the cycle was refused before or during the search
    BAD_REQUEST = "bad_request"
    INTERNAL_ERROR = "internal_error"
    RISK_ERROR = "risk_error"
    BAD_PEER_PLAN = "bad_peer_plan"
    GOAL_IN_STATIC_OBSTACLE = "goal_in_static_obstacle"
    GOAL_OUTSIDE_ARENA = "goal_outside_arena"
    START_IN_STATIC_OBSTACLE = "start_in_static_obstacle"


def reason_text(outcome: PlanOutcome, detail: str = "") -> str:
    """The reason as logged and published: the kind, then the detail after a colon if there is one."""
    return f"{outcome.value}: {detail}" if detail else outcome.value
