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
:class:`~scaffold_agents.runtime.bus.Bus`. Every subscription receives through
the transport's own :class:`~scaffold_agents.runtime.inbox.Inbox` (key and
payload checks, rate limit, receive-side impairment), in simulated time; with
``wire_kinds`` the listed key kinds travel as bytes through ``wire.encode`` and
the inbox decodes them, so the decoder is exercised too. The links to the
router are the inbox's :class:`~scaffold_agents.runtime.inbox.OrderedLink`.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import random
from collections import Counter
from dataclasses import dataclass
from typing import Callable

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.bus import Clock, Handler, Received
from scaffold_agents.runtime.inbox import Impairment, Inbox, OrderedLink, Rejections


@dataclass(frozen=True)
class LinkModel:
    """One endpoint's link to the router, the same each way (seconds, probability)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0

    def __post_init__(self) -> None:
        if not (self.delay_s >= 0 and 0 <= self.jitter_s <= max(self.delay_s, 0.0) and 0 <= self.loss < 1):
            raise ValueError("need delay_s >= 0, 0 <= jitter_s <= delay_s and 0 <= loss < 1")


def _link(model: LinkModel, rng: random.Random) -> OrderedLink:
    """One direction of an endpoint's link to the router."""
    return OrderedLink(model.delay_s, model.jitter_s, model.loss, rng)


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
    inbox: Inbox  # the transport's receive pipeline: checks, rate limit, receive-side impairment
    delivered: int = 0

    @property
    def skipped(self) -> int:
        return self.inbox.skipped


class SimNetwork:
    """The router, every endpoint's link, and the queue of messages in flight."""

    PEER_KINDS = frozenset({"plan"})

    def __init__(self, links: dict[str, LinkModel], seed: int, wire_kinds: frozenset[str] = frozenset(),
                 scope: str = "links") -> None:
        if scope not in ("links", "peers"):
            raise ValueError(f"scope must be 'links' or 'peers', not {scope!r}")
        self.scope = scope
        root = random.Random(seed)
        self._up = {name: _link(model, random.Random(root.getrandbits(64))) for name, model in links.items()}
        self._down = {name: _link(model, random.Random(root.getrandbits(64))) for name, model in links.items()}
        self._subs: list[_Subscription] = []
        self._match_cache: dict[str, list[_Subscription]] = {}
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()
        self._tokens: dict[str, str] = {}  # key -> endpoint
        self._watchers: list[tuple[str, Callable[[str, bool], None]]] = []
        self.wire_kinds = wire_kinds
        self.rejections: dict[str, Rejections] = {}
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
    def bus(self, endpoint: str, clock: Clock) -> "SimBus":
        self.rejections.setdefault(endpoint, Rejections())
        return SimBus(self, endpoint, clock)

    def _hop(self, table: dict[str, OrderedLink], endpoint: str) -> OrderedLink | None:
        hop = table.get(endpoint)
        return None if hop is None or hop.ideal else hop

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

    def _deliver(self, sub: _Subscription, key: str, payload: bytes | wire.Message, t: float) -> None:
        """A message reaches ``sub``'s endpoint at ``t``: its inbox says what the handler gets, and when."""
        for received in sub.inbox.receive(key, payload, t):
            if received.received_at > t:  # held by a receive-side impairment
                self._push(received.received_at, functools.partial(self._handle, sub, received))
            else:
                self._handle(sub, received)

    def _handle(self, sub: _Subscription, received: Received) -> None:
        sub.delivered += 1
        self.delivered[received.parsed.kind] += 1
        sub.handler(received)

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

    def __init__(self, network: SimNetwork, endpoint: str, clock: Clock) -> None:
        self.network = network
        self.endpoint = endpoint
        self.clock = clock
        self.rejections = network.rejections[endpoint]
        # Set by the harness around a planning cycle: a plan leaves when its computation would end.
        self.send_delay_s = 0.0

    def publish(self, key: str, message: wire.Message) -> None:
        self.network.publish(self.endpoint, key, message, self.clock.now() + self.send_delay_s)

    def subscribe(self, key_expr: str, handler: Handler, *, expected: type[wire.Message] | None = None,
                  impairment: Impairment | None = None, min_interval_s: float = 0.0) -> _Subscription:
        inbox = Inbox(self.rejections, expected=expected, min_interval_s=min_interval_s, impairment=impairment)
        sub = _Subscription(self.endpoint, key_expr, handler, inbox)
        self.network.subscribe(sub)
        return sub

    def declare_token(self, key: str) -> str:
        self.network.declare_token(self.endpoint, key)
        return key

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        self.network.watch_liveliness(key_expr, on_change)
