"""What one robot knows about the others: their latest plans, poses and liveliness.

Filled from zenoh callbacks, read by the planning loop, so every method takes
the lock briefly and copies nothing large (messages are immutable).
Ages follow docs/design.md section 4: age = now - made_at + clock skew bound.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from scaffold_agents.runtime import wire


@dataclass
class PeerState:
    robot_id: str
    plan: wire.Plan | None = None
    plan_received_at: float = 0.0
    # Age of the latest plan when it reached us (transport latency + skew bound).
    plan_age_at_receipt_s: float = 0.0
    pose: wire.Pose | None = None
    alive: bool | None = None  # None: no liveliness news yet
    lost_at: float | None = None  # our clock when its liveliness went (None while alive or unknown)
    plans_received: int = 0
    stale_plans_dropped: int = 0


@dataclass
class PeerTable:
    own_id: str
    skew_bound_s: float
    _peers: dict[str, PeerState] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def _peer(self, robot_id: str) -> PeerState:
        peer = self._peers.get(robot_id)
        if peer is None:
            peer = self._peers[robot_id] = PeerState(robot_id)
        return peer

    def on_plan(self, plan: wire.Plan, received_at: float) -> bool:
        """Keep ``plan`` if it is newer than what we hold; return whether it was kept.

        Ordered by ``made_at`` (not seq) so a restarted peer whose seq starts
        again at 0 is still believed; duplicates and late arrivals are dropped.
        """
        if plan.robot_id == self.own_id:
            return False
        with self._lock:
            peer = self._peer(plan.robot_id)
            if peer.plan is not None and plan.made_at <= peer.plan.made_at:
                peer.stale_plans_dropped += 1
                return False
            peer.plan = plan
            peer.plan_received_at = received_at
            peer.plan_age_at_receipt_s = max(0.0, received_at - plan.made_at) + self.skew_bound_s
            peer.plans_received += 1
            return True

    def on_pose(self, pose: wire.Pose) -> None:
        with self._lock:
            peer = self._peer(pose.body)
            if peer.pose is None or pose.t > peer.pose.t:
                peer.pose = pose

    def on_liveliness(self, robot_id: str, alive: bool, now: float) -> bool:
        """``now``: our clock at the news; a loss is dated by the first report of it.
        Returns whether the news changed what we believe (a loss, or a peer back)."""
        if robot_id == self.own_id:
            return False
        with self._lock:
            peer = self._peer(robot_id)
            changed = peer.alive is not alive
            if alive:
                peer.lost_at = None
            elif peer.alive is not False:
                peer.lost_at = now
            peer.alive = alive
            return changed

    def snapshot(self) -> list[PeerState]:
        """Copies of every peer's state, for one planning cycle."""
        with self._lock:
            return [PeerState(**vars(p)) for p in self._peers.values()]

    def ages_at_receipt_ms(self) -> dict[str, float]:
        with self._lock:
            return {p.robot_id: p.plan_age_at_receipt_s * 1e3 for p in self._peers.values() if p.plan is not None}
