"""Zenoh transport: sessions from the fleet config, typed publish/subscribe, liveliness.

Everything that touches zenoh lives here. What a process gets:

- :func:`zenoh_config` builds a session config from the fleet file's ``[zenoh]``
  table (mode, explicit endpoints, multicast scouting off unless asked, gossip
  off, a short lease so a frozen drone is noticed in about a second,
  timestamps on, shared memory off where processes stand in for machines).
  With ``[zenoh.tls]`` every link is mutual TLS with this process's own
  certificate (``identity``, or the ``SCAFFOLD_IDENTITY`` environment variable)
  and nothing but TLS is allowed; a router also gets the fleet's access-control
  rules (:mod:`scaffold_agents.security.acl`). Plain TCP logs a warning.
- :class:`Transport` wraps one session. ``subscribe`` runs every sample through
  an :class:`~scaffold_agents.runtime.inbox.Inbox` (impairment, wire format, key
  layout, key-payload agreement, rate limit) and hands the handler only valid
  messages; anything else is counted per reason with a rate-limited log line.
  Handlers run on zenoh threads: they must be short, and whatever they raise is
  caught, counted and logged (a callback never raises).
- An :class:`~scaffold_agents.runtime.inbox.Impairment` on a subscription delays,
  jitters, drops and duplicates samples; held ones wait in a delay line that
  delivers in time order, as a real link would.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import itertools
import json
import logging
import os
import threading
import time
from collections import Counter
from typing import Any, Callable

import zenoh

from scaffold_agents.errors import UserError
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.bus import Handler, Received
from scaffold_agents.runtime.config import Zenoh as ZenohSettings
from scaffold_agents.runtime.config import is_loopback_endpoint
from scaffold_agents.runtime.inbox import Impairment, Inbox, Rejections

log = logging.getLogger("scaffold.transport")


class TransportError(UserError):
    """Zenoh could not be opened as configured."""


ENV_IDENTITY = "SCAFFOLD_IDENTITY"
ENV_KEYS_DIR = "SCAFFOLD_KEYS_DIR"
_warned: set[str] = set()


def _warn_once(text: str) -> None:
    if text not in _warned:
        _warned.add(text)
        log.warning("%s", text)


def tls_settings(settings: ZenohSettings, identity: str | None) -> dict[str, object]:
    """The ``transport/link/...`` values for mutual TLS as ``identity`` (empty without ``[zenoh.tls]``)."""
    tls = settings.tls
    if tls is None:
        return {}
    from scaffold_agents.security.certs import KeysError, KeyStore

    name = identity or os.environ.get(ENV_IDENTITY)
    keys_dir = os.environ.get(ENV_KEYS_DIR) or tls.keys_dir
    if not name:
        raise TransportError(f"the fleet uses TLS ([zenoh.tls]): this process needs its own certificate; "
                             f"set {ENV_IDENTITY} to its name (robot-<id>, lab, mocap, recorder, monitor, "
                             f"operator-<name>, router)")
    try:
        ca, cert, key = KeyStore(keys_dir).check_identity(name)
    except KeysError as exc:
        raise TransportError(str(exc)) from None
    from scaffold_agents.security.tls import link_settings

    return link_settings(ca.resolve(), cert.resolve(), key.resolve(), verify_name=tls.verify_name)


def zenoh_config(
    settings: ZenohSettings,
    *,
    mode: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    identity: str | None = None,
    access_control: dict | None = None,
) -> zenoh.Config:
    """A zenoh session config for one process; ``mode``/``connect``/``listen`` override the fleet file.

    ``identity`` names this process's certificate when the fleet uses TLS
    (default: ``$SCAFFOLD_IDENTITY``); ``access_control`` is a router's rules.
    """
    config = zenoh.Config()
    connect = settings.connect if connect is None else connect
    listen = settings.listen if listen is None else listen
    plain = [e for e in [*connect, *listen] if not e.startswith(("tls/", "quic/"))]
    if settings.tls is None and plain:
        if settings.insecure or not all(is_loopback_endpoint(e) for e in plain):
            _warn_once(f"{'insecure: ' if settings.insecure else ''}plain TCP ({', '.join(plain)}): anyone who "
                       f"can reach these ports can publish to the fleet (commands, plans, poses); use [zenoh.tls] "
                       f"on a shared network")
        else:
            _warn_once(f"plain TCP on this machine ({', '.join(plain)}): any local user can publish to the "
                       f"fleet; use [zenoh.tls] beyond a demo")
    values: dict[str, object] = {
        "mode": mode or settings.mode,
        "connect/endpoints": connect,
        "listen/endpoints": listen,
        "scouting/multicast/enabled": settings.multicast_scouting,
        "scouting/gossip/enabled": settings.gossip,
        "transport/link/tx/lease": settings.lease_ms,
        "transport/shared_memory/enabled": settings.shared_memory,
        "timestamping/enabled": {"router": True, "peer": True, "client": True},
        "connect/retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2},
        **tls_settings(settings, identity),
    }
    if access_control is not None:
        values["access_control"] = access_control
    try:
        for path, value in values.items():
            config.insert_json5(path, json.dumps(value))
    except zenoh.ZError as exc:
        raise TransportError(f"invalid zenoh setting {path}={value!r}: {exc}") from None
    return config


class RejectionLog(Rejections):
    """Counts rejected samples per reason; logs at most one line per reason per ``period_s``."""

    def __init__(self, period_s: float = 5.0) -> None:
        super().__init__()
        self.period_s = period_s
        self._last_logged: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()
        self._lock = threading.Lock()

    def reject(self, reason: str, key: str, detail: str) -> None:
        now = time.monotonic()
        with self._lock:
            self.counts[reason] += 1
            last = self._last_logged.get(reason)
            if last is not None and now - last < self.period_s:
                self._suppressed[reason] += 1
                return
            suppressed = self._suppressed.pop(reason, 0)
            self._last_logged[reason] = now
        more = f" (+{suppressed} more since the last report)" if suppressed else ""
        log.warning("rejected message on %s: %s: %s%s", key, reason, detail[:300], more)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())


class _DelayLine:
    """One thread that releases held samples at their due time, in order.

    Dues are Unix times, as the inboxes give them (converting each to the monotonic clock would
    add a different rounding to each and could swap two held to the same instant). A held sample
    waits at most its impairment's delay, so a wall-clock step moves only those few.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="scaffold-delay-line", daemon=True)
        self._thread.start()

    def push(self, due: float, deliver: Callable[[], None]) -> None:
        with self._cond:
            heapq.heappush(self._heap, (due, next(self._order), deliver))
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._heap or self._heap[0][0] > time.time()):
                    timeout = None if not self._heap else max(0.0, self._heap[0][0] - time.time())
                    self._cond.wait(timeout)
                if self._closed:
                    return
                _, _, deliver = heapq.heappop(self._heap)
            deliver()


class Subscription:
    """A zenoh subscriber driving an :class:`~scaffold_agents.runtime.inbox.Inbox` on the wall clock."""

    def __init__(self, transport: "Transport", key_expr: str, handler: Handler, inbox: Inbox) -> None:
        self._transport = transport
        self._handler = handler
        self._inbox = inbox
        self._lock = threading.Lock()  # zenoh may call back on several threads; an inbox takes one at a time
        self.delivered = 0
        self._subscriber = transport.session.declare_subscriber(key_expr, self._on_sample)

    @property
    def skipped(self) -> int:
        """Valid samples the rate limit (``min_interval_s``) let pass by."""
        return self._inbox.skipped

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a zenoh thread: it must never raise.
        try:
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            stamp = sample.timestamp
            source_time = stamp.get_time_as_ntp64().as_nanos() * 1e-9 if stamp is not None else None
        except Exception as exc:  # pragma: no cover - zenoh objects misbehaving
            self._transport.rejections.reject("envelope", "?", f"unreadable sample: {exc}")
            return
        with self._lock:
            now = time.time()
            taken = self._inbox.receive(key, payload, now, source_time)
        for received in taken:
            if received.received_at <= now:
                self._deliver(received)
            else:  # held by the impairment
                release = functools.partial(self._deliver_held, received)
                self._transport._delay_line().push(received.received_at, release)

    def _deliver_held(self, received: Received) -> None:
        # Stamped when it is released: the delay line's thread may wake late.
        self._deliver(dataclasses.replace(received, received_at=time.time()))

    def _deliver(self, received: Received) -> None:
        try:
            self._handler(received)
            self.delivered += 1
        except Exception:
            self._transport.rejections.reject("handler", received.key, "handler raised")
            log.exception("handler for %s raised", received.key)

    def close(self) -> None:
        try:
            self._subscriber.undeclare()
        except zenoh.ZError:
            pass


class Transport:
    """One zenoh session of one process, speaking the fleet's wire format."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.rejections = RejectionLog()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscriptions: list[Subscription] = []
        self._tokens: list[zenoh.LivelinessToken] = []
        self._liveliness_subs: list[zenoh.Subscriber] = []
        self._delay: _DelayLine | None = None
        self._lock = threading.Lock()

    @classmethod
    def open(cls, settings: ZenohSettings, *, mode: str | None = None, connect: list[str] | None = None,
             listen: list[str] | None = None, timeout_s: float = 10.0, identity: str | None = None) -> "Transport":
        """Open a session; retries while a router we must connect to is still starting.

        ``identity``: this process's certificate name when the fleet uses TLS (default ``$SCAFFOLD_IDENTITY``).
        """
        config_args: dict[str, Any] = dict(mode=mode, connect=connect, listen=listen, identity=identity)
        deadline = time.monotonic() + timeout_s
        delay = 0.05
        while True:
            try:
                return cls(zenoh.open(zenoh_config(settings, **config_args)))
            except zenoh.ZError as exc:
                if time.monotonic() + delay > deadline:
                    endpoints = connect if connect is not None else settings.connect
                    hint = ("; TLS: is the router up, and this process's certificate signed by the fleet's CA "
                            "and the router's valid for the host dialled?") if settings.tls is not None else ""
                    raise TransportError(f"cannot open a zenoh session (mode {mode or settings.mode}, "
                                         f"connect {endpoints}, listen {listen or settings.listen}): "
                                         f"{exc}{hint}") from None
                time.sleep(delay)
                delay = min(delay * 2, 0.5)

    def _delay_line(self) -> _DelayLine:
        with self._lock:
            if self._delay is None:
                self._delay = _DelayLine()
            return self._delay

    def publish(self, key: str, message: wire.Message) -> None:
        """Encode and put ``message`` on ``key`` (declaring a publisher on first use)."""
        payload = wire.encode(message)
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
            self._publishers[key] = publisher
        publisher.put(payload)

    def publish_raw(self, key: str, payload: bytes) -> None:
        """Put arbitrary bytes (for fuzzing and hostile-peer tests)."""
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def subscribe(self, key_expr: str, handler: Handler, *, expected: type[wire.Message] | None = None,
                  impairment: Impairment | None = None, min_interval_s: float = 0.0) -> Subscription:
        inbox = Inbox(self.rejections, expected=expected, min_interval_s=min_interval_s, impairment=impairment)
        subscription = Subscription(self, key_expr, handler, inbox)
        self._subscriptions.append(subscription)
        return subscription

    def declare_token(self, key: str) -> zenoh.LivelinessToken:
        token = self.session.liveliness().declare_token(key)
        self._tokens.append(token)
        return token

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        """Call ``on_change(key, alive)`` for every token matching ``key_expr``, now and later.

        A token whose key is not one of the fleet's (``keys.parse`` refuses it: anyone on the
        network may declare one) is rejected and counted like a bad sample, never handed on.
        """

        def callback(sample: zenoh.Sample) -> None:
            try:
                key = str(sample.key_expr)
                try:
                    keys.parse(key)
                except keys.KeyLayoutError as exc:
                    self.rejections.reject("key", key, f"liveliness token: {exc}")
                    return
                on_change(key, sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("liveliness handler for %s raised", key_expr)

        self._liveliness_subs.append(
            self.session.liveliness().declare_subscriber(key_expr, callback, history=True)
        )

    def close(self) -> None:
        for subscription in self._subscriptions:
            subscription.close()
        if self._delay is not None:
            self._delay.close()
        items: list[Any] = [*self._liveliness_subs, *self._tokens, *self._publishers.values()]
        for item in items:
            try:
                item.undeclare()
            except zenoh.ZError:
                pass
        try:
            self.session.close()
        except zenoh.ZError:
            pass

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
