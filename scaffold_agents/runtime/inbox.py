"""What one subscription does with each sample it receives, with no network and no clock.

An :class:`Inbox` is handed a sample (its key, its payload and when it arrived)
and answers with what to deliver and when, or nothing. In order:

1. :class:`Impairment` (through an :class:`OrderedLink`): the sample is lost, held for
   ``delay_s + U(-jitter_s, jitter_s)`` (released no earlier than the one before it: a
   link keeps order) or doubled. It stands for the link, so it comes before anything the
   receiver does. The simulated network's links to its router are :class:`OrderedLink` too.
2. The rate limit: per key, a sample closer than ``min_interval_s`` to the last one
   taken is skipped, undecoded (a 100 Hz mocap stream for a 10 Hz predictor: decoding
   is most of the cost). Not a rejection: it was not looked at.
3. The checks: the key is one of the fleet's (``keys.parse``), the payload decodes
   (``wire.decode``, restricted to ``expected``) and may travel on that key
   (``keys.payload_matches_key``). A sample that fails is counted in :class:`Rejections`
   under its reason and not delivered. Only a sample that passes takes its key's
   rate-limit slot, so a garbage payload cannot shut out the valid one after it.

The zenoh transport (:mod:`scaffold_agents.runtime.transport`) drives one per
subscription with the wall clock and a delay-line thread; the harness's simulated
network (:mod:`scaffold_agents.eval.network`) drives one with simulated time and its
event queue. An inbox is not thread-safe: its driver serialises calls.
"""

from __future__ import annotations

import random
from collections import Counter
from dataclasses import dataclass
from typing import cast

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.bus import Received


@dataclass(frozen=True)
class Impairment:
    """Artificial link trouble on a subscription: every sample is held for
    ``delay_s + U(-jitter_s, jitter_s)`` (never reordered: a sample is released
    no earlier than the one before it), dropped with probability ``loss``, or
    delivered twice with probability ``duplicate``."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    seed: int | None = None

    def __post_init__(self) -> None:
        if not (self.delay_s >= 0 and 0 <= self.jitter_s <= max(self.delay_s, 0.0)):
            raise ValueError("need delay_s >= 0 and 0 <= jitter_s <= delay_s")
        if not (0 <= self.loss < 1 and 0 <= self.duplicate < 1):
            raise ValueError("loss and duplicate are probabilities in [0, 1)")

    @property
    def active(self) -> bool:
        return self.delay_s > 0 or self.loss > 0 or self.duplicate > 0


class OrderedLink:
    """One direction of an impaired link, sans IO: when what enters it at ``t`` leaves.

    Lost with probability ``loss``; otherwise held ``delay_s + U(-jitter_s, jitter_s)`` and released
    no earlier than the one before it (a link keeps order: under a burst later messages wait a
    little longer than their own draw). Draws from ``rng`` only for what is nonzero, so a seeded
    run is the same whatever else is configured.
    """

    def __init__(self, delay_s: float, jitter_s: float, loss: float, rng: random.Random) -> None:
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self.loss = loss
        self.rng = rng
        self.last_due = -float("inf")
        self.dropped = 0

    @property
    def ideal(self) -> bool:
        return self.delay_s == 0 and self.loss == 0

    def due(self, t: float) -> float | None:
        """When a message entering the link at ``t`` leaves it, or None if it is lost."""
        if self.loss > 0 and self.rng.random() < self.loss:
            self.dropped += 1
            return None
        if self.delay_s == 0:
            out = t
        else:
            out = t + (self.delay_s + (self.rng.uniform(-self.jitter_s, self.jitter_s) if self.jitter_s > 0 else 0.0))
        if self.last_due > t + (self.delay_s + self.jitter_s):
            self.last_due = t  # nothing is held that long: the clock stepped back, so order afresh
        out = max(out, self.last_due)
        self.last_due = out
        return out


class Rejections:
    """Samples refused, counted per reason (shared by an endpoint's subscriptions)."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()

    def reject(self, reason: str, key: str, detail: str) -> None:
        self.counts[reason] += 1

    def snapshot(self) -> dict[str, int]:
        return dict(self.counts)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class Inbox:
    """One subscription's receive pipeline: impairment, rate limit, checks (see the module's text)."""

    # Hostile key churn must not grow the throttle's per-key table without bound.
    MAX_THROTTLED_KEYS = 4096

    def __init__(self, rejections: Rejections, *, expected: type[wire.Message] | None = None,
                 min_interval_s: float = 0.0, impairment: Impairment | None = None) -> None:
        self.rejections = rejections
        self.expected = expected
        self.min_interval_s = min_interval_s
        imp = impairment if impairment is not None and impairment.active else None
        self._rng = random.Random(imp.seed if imp is not None else None)
        self._link = OrderedLink(imp.delay_s, imp.jitter_s, imp.loss, self._rng) if imp is not None else None
        self._duplicate = imp.duplicate if imp is not None else 0.0
        self._last_taken: dict[str, float] = {}
        self.skipped = 0

    def receive(self, key: str, payload: bytes | wire.Message, t: float,
                source_time: float | None = None) -> tuple[Received, ...]:
        """What to deliver of a sample that arrived at ``t``: nothing, once, or twice (a duplicate).

        ``payload`` is the bytes off the wire, or a message object that never was on one (the
        harness's in-process kinds: checked against its key, not decoded). Each result's
        ``received_at`` is when it is due (``t`` unless impaired).
        """
        due = self._link.due(t) if self._link is not None else t
        if due is None:
            return ()
        if self._too_soon(key, due):
            self.skipped += 1
            return ()
        checked = self._check(key, payload)
        if checked is None:
            return ()
        self._take_slot(key, due)
        received = Received(key, checked[0], checked[1], due, source_time)
        if self._duplicate > 0 and self._rng.random() < self._duplicate:
            return received, received
        return (received,)

    def _check(self, key: str, payload: bytes | wire.Message) -> tuple[keys.ParsedKey, wire.AnyMessage] | None:
        """The parsed key and the valid message, or None once the rejection is counted."""
        try:
            parsed = keys.parse(key)
        except keys.KeyLayoutError as exc:
            self.rejections.reject("key", key, str(exc))
            return None
        message: wire.AnyMessage
        if isinstance(payload, wire.Message):
            message = cast("wire.AnyMessage", payload)  # every Message subclass is one of AnyMessage's
            if self.expected is not None and type(message) is not self.expected:
                self.rejections.reject("type", key, f"expected {self.expected.TYPE}, got {message.TYPE}")
                return None
        else:
            try:
                message = wire.decode(payload, self.expected or parsed.message_type)
            except wire.DecodeError as exc:
                self.rejections.reject(exc.reason, key, exc.detail)
                return None
            except Exception as exc:  # decode is total; this is defence in depth
                self.rejections.reject("schema", key, f"{type(exc).__name__}: {exc}")
                return None
        mismatch = keys.payload_matches_key(parsed, message)
        if mismatch is not None:
            self.rejections.reject(mismatch[0], key, mismatch[1])
            return None
        return parsed, message

    def _too_soon(self, key: str, t: float) -> bool:
        """True if a sample on ``key`` at ``t`` comes within ``min_interval_s`` of the last valid one taken."""
        if self.min_interval_s <= 0:
            return False
        last = self._last_taken.get(key)
        # A clock that stepped back (t before the last one taken) restarts the interval.
        return last is not None and 0 <= t - last < self.min_interval_s

    def _take_slot(self, key: str, t: float) -> None:
        if self.min_interval_s <= 0:
            return
        if key not in self._last_taken and len(self._last_taken) >= self.MAX_THROTTLED_KEYS:
            self._last_taken.clear()
        self._last_taken[key] = t
