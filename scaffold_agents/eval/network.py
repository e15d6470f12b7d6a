"""A simulated network in simulated time: the harness's stand-in for Zenoh and the delay proxy.

The topology is the launcher's (``scaffold launch --delay``): every process is a
client of one router; each robot's link to the router is impaired, the lab's
is not. A message from endpoint A to endpoint B therefore crosses A's link
up to the router and B's link down from it, each hop held for

    delay + U(-jitter, +jitter)   (never below zero),

released no earlier than the message before it on the same hop (a link keeps
order, as the proxy's TCP stream does; under a burst later messages wait a
little longer than their own draw), and dropped with probability ``loss``.
A plan from one delayed robot to another is late by the sum of two hops, the
mocap by one, exactly as in the real-process path (``scope="links"``).

``scope="peers"`` is the protocol of RMADER's delay study instead: only what
robots tell each other (their plans) is late, once end to end (on the
receiver's hop), and sensing (mocap of every body) arrives on time. That
isolates the coordination protocol from the tracker's own pose latency.

Nothing here reads a clock: :class:`SimNetwork` keeps an event queue in
simulated seconds and the harness pops due events (:meth:`SimNetwork.pop_due`).
:class:`SimBus` is one endpoint's view, implementing the robot's
:class:`~scaffold_agents.runtime.bus.Bus`; with ``wire_kinds`` the listed key
kinds travel as bytes through ``wire.encode`` / ``wire.decode`` and the key
checks, as the real transport does, so validation is exercised.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import random
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.transport import Handler, Received


@dataclass(frozen=True)
class LinkModel:
    """One endpoint's link to the router, the same each way (seconds, probability)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0

    def __post_init__(self) -> None:
        if not (self.delay_s >= 0 and 0 <= self.jitter_s <= max(self.delay_s, 0.0) and 0 <= self.loss < 1):
            raise ValueError("need delay_s >= 0, 0 <= jitter_s <= delay_s and 0 <= loss < 1")

    @property
    def ideal(self) -> bool:
        return self.delay_s == 0 and self.loss == 0


def key_matches(expr: str, key: str) -> bool:
    """Zenoh key-expression matching for the wildcards the fleet uses: ``*`` one chunk, ``**`` any."""
    return _match(expr.split("/"), key.split("/"))


def _match(pattern: list[str], parts: list[str]) -> bool:
    if not pattern:
        return not parts
    head = pattern[0]
    if head == "**":
        return any(_match(pattern[1:], parts[i:]) for i in range(len(parts) + 1))
    if not parts:
        return False
    if head == "*" or head == parts[0]:
        return _match(pattern[1:], parts[1:])
    return False


@dataclass
class _Subscription:
    endpoint: str
    key_expr: str
    handler: Handler
    expected: type[wire.Message] | None
    # As the transport: per key, samples closer than this to the last one taken are skipped.
    min_interval_s: float = 0.0
    last_taken: dict[str, float] = field(default_factory=dict)
    delivered: int = 0
    skipped: int = 0


@dataclass
class _Hop:
    """One direction of one link: its model, its RNG and the last release time (order)."""

    model: LinkModel
    rng: random.Random
    last_due: float = -float("inf")
    dropped: int = 0

    def due(self, t: float) -> float | None:
        """When a message entering the hop at ``t`` leaves it, or None if it is lost."""
        m = self.model
        if m.loss > 0 and self.rng.random() < m.loss:
            self.dropped += 1
            return None
        if m.delay_s == 0:
            out = t
        else:
            out = t + max(0.0, m.delay_s + (self.rng.uniform(-m.jitter_s, m.jitter_s) if m.jitter_s > 0 else 0.0))
        out = max(out, self.last_due)
        self.last_due = out
        return out


@dataclass
class RejectionCounts:
    """What the simulated transport refused to deliver, per reason (like the transport's RejectionLog)."""

    counts: Counter = field(default_factory=Counter)

    def reject(self, reason: str) -> None:
        self.counts[reason] += 1

    def snapshot(self) -> dict[str, int]:
        return dict(self.counts)


class SimNetwork:
    """The router, every endpoint's link, and the queue of messages in flight."""

    PEER_KINDS = frozenset({"plan"})

    def __init__(self, links: dict[str, LinkModel], seed: int, wire_kinds: frozenset[str] = frozenset(),
                 scope: str = "links") -> None:
        if scope not in ("links", "peers"):
            raise ValueError(f"scope must be 'links' or 'peers', not {scope!r}")
        self.scope = scope
        root = random.Random(seed)
        self._up = {name: _Hop(model, random.Random(root.getrandbits(64))) for name, model in links.items()}
        self._down = {name: _Hop(model, random.Random(root.getrandbits(64))) for name, model in links.items()}
        self._subs: list[_Subscription] = []
        self._match_cache: dict[str, list[_Subscription]] = {}
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()
        self._tokens: dict[str, str] = {}  # key -> endpoint
        self._watchers: list[tuple[str, Callable[[str, bool], None]]] = []
        self.wire_kinds = wire_kinds
        self.rejections: dict[str, RejectionCounts] = {}
        self.sent: Counter[str] = Counter()
        self.delivered: Counter[str] = Counter()
        self.taps: list[Callable[[str, str, wire.Message, float], None]] = []

    # -- the event queue ---------------------------------------------------------------
    def _push(self, due: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._queue, (due, next(self._order), action))

    @property
    def next_due(self) -> float:
        return self._queue[0][0] if self._queue else float("inf")

    def pop_due(self, now: float) -> list[Callable[[], None]]:
        """Actions of every message whose time has come (in time order); the caller runs them."""
        out = []
        queue = self._queue
        while queue and queue[0][0] <= now + 1e-12:
            out.append(heapq.heappop(queue)[2])
        return out

    # -- endpoints ------------------------------------------------------------------------
    def bus(self, endpoint: str, clock) -> "SimBus":
        self.rejections.setdefault(endpoint, RejectionCounts())
        return SimBus(self, endpoint, clock)

    def _hop(self, table: dict[str, _Hop], endpoint: str) -> _Hop | None:
        hop = table.get(endpoint)
        return None if hop is None or hop.model.ideal else hop

    def subscribe(self, sub: _Subscription) -> None:
        self._subs.append(sub)
        self._match_cache.clear()

    def _subscribers(self, key: str) -> list[_Subscription]:
        found = self._match_cache.get(key)
        if found is None:
            found = self._match_cache[key] = [s for s in self._subs if key_matches(s.key_expr, key)]
        return found

    def publish(self, endpoint: str, key: str, message: wire.Message, t: float) -> None:
        """``endpoint`` puts ``message`` on ``key`` at simulated time ``t``."""
        kind = keys.parse(key).kind
        self.sent[kind] += 1
        for tap in self.taps:
            tap(endpoint, key, message, t)
        payload = wire.encode(message) if kind in self.wire_kinds else message
        up = self._hop(self._up, endpoint) if self.scope == "links" else None
        if up is None:
            self._route(key, payload, t)
            return
        at_router = up.due(t)
        if at_router is not None:
            self._push(at_router, lambda: self._route(key, payload, at_router))

    def _route(self, key: str, payload, t: float) -> None:
        """The router forwards a message that reached it at ``t`` to every matching subscriber."""
        delayed = self.scope == "links" or keys.parse(key).kind in self.PEER_KINDS
        for sub in self._subscribers(key):
            down = self._hop(self._down, sub.endpoint) if delayed else None
            if down is None:
                self._push(t, functools.partial(self._deliver, sub, key, payload, t))
                continue
            due = down.due(t)
            if due is not None:
                self._push(due, functools.partial(self._deliver, sub, key, payload, due))

    def _deliver(self, sub: _Subscription, key: str, payload, t: float) -> None:
        if sub.min_interval_s > 0:
            last = sub.last_taken.get(key)
            if last is not None and t - last < sub.min_interval_s:
                sub.skipped += 1
                return
            sub.last_taken[key] = t
        parsed = keys.parse(key)
        if isinstance(payload, (bytes, bytearray)):
            rejections = self.rejections[sub.endpoint]
            try:
                message = wire.decode(payload, sub.expected or parsed.message_type)
            except wire.DecodeError as exc:
                rejections.reject(exc.reason)
                return
            mismatch = keys.payload_matches_key(parsed, message)
            if mismatch is not None:
                rejections.reject(mismatch[0])
                return
        else:
            message = payload
        sub.delivered += 1
        self.delivered[parsed.kind] += 1
        sub.handler(Received(key, parsed, message, t, None))

    # -- liveliness -------------------------------------------------------------------------
    def declare_token(self, endpoint: str, key: str) -> None:
        self._tokens[key] = endpoint
        for expr, on_change in self._watchers:
            if key_matches(expr, key):
                on_change(key, True)

    def undeclare_token(self, key: str) -> None:
        if self._tokens.pop(key, None) is not None:
            for expr, on_change in self._watchers:
                if key_matches(expr, key):
                    on_change(key, False)

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        self._watchers.append((key_expr, on_change))
        for key in list(self._tokens):  # history, as the transport's liveliness subscriber has
            if key_matches(key_expr, key):
                on_change(key, True)


class SimBus:
    """One endpoint's :class:`~scaffold_agents.runtime.bus.Bus` on a :class:`SimNetwork`."""

    def __init__(self, network: SimNetwork, endpoint: str, clock) -> None:
        self.network = network
        self.endpoint = endpoint
        self.clock = clock
        self.rejections = network.rejections[endpoint]
        # Set by the harness around a planning cycle: a plan leaves when its computation would end.
        self.send_delay_s = 0.0

    def publish(self, key: str, message: wire.Message) -> None:
        self.network.publish(self.endpoint, key, message, self.clock.now() + self.send_delay_s)

    def subscribe(self, key_expr: str, handler: Handler, *, expected: type[wire.Message] | None = None,
                  impairment=None, min_interval_s: float = 0.0) -> _Subscription:
        # Receive-side impairment (``scaffold robot --loss``) is the link's loss here.
        sub = _Subscription(self.endpoint, key_expr, handler, expected, min_interval_s)
        self.network.subscribe(sub)
        return sub

    def declare_token(self, key: str) -> str:
        self.network.declare_token(self.endpoint, key)
        return key

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        self.network.watch_liveliness(key_expr, on_change)
