"""Malformed messages on every key a fleet uses, from a real zenoh session.

For ``scaffold bench faults``, case ``garbage``.

Every ``period_s`` one payload goes to each key of the fleet (docs/design.md section 3:
every body's mocap, every robot's plan and status, the command keys, truth, the bridge's
status) plus one key outside the layout, cycling through the kinds below; every
``huge_every`` rounds one payload over the wire size limit goes to one key in turn. The
session also holds liveliness tokens for a robot the fleet does not have and for a key
that is not a robot's. None of it may ever be accepted: a receiver rejects and counts
it (runtime/transport.py), and flies on.

Nothing here is a valid message on its own key: a well-formed pose goes only to another
body's key or to a key of another kind, a command only with a sender that is not its key's.
"""

from __future__ import annotations

import random
import threading
import time
from collections import Counter
from typing import Callable

import msgpack

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet
from scaffold_agents.runtime.transport import Transport

SENDER = "garbage"
GHOST = "ghost"  # a robot id the fleet does not have


def _pose(body: str) -> wire.Pose:
    return wire.Pose(body=body, t=time.time(), position=(1.0, 1.0, 1.0))


def _kinds(fleet: Fleet, rng: random.Random) -> dict[str, Callable[[str], bytes]]:
    """Payload makers by kind, each given the key it goes to."""
    bodies = [r.id for r in fleet.robots] + [h.id for h in fleet.humans]

    def other_body(key: str) -> str:
        name = key.rsplit("/", 1)[-1]
        return next((b for b in bodies if b != name), GHOST)

    def envelope(type_name: object, body: object, version: object = wire.SCHEMA_VERSION) -> bytes:
        return msgpack.packb({"v": version, "type": type_name, "body": body}, use_bin_type=True)

    return {
        "random_bytes": lambda key: rng.randbytes(rng.randint(0, 300)),
        "not_an_envelope": lambda key: msgpack.packb([1, "two", None, {"x": 3.0}]),
        "wrong_version": lambda key: envelope("pose", {"body": "cf1"}, version=999),
        "unknown_type": lambda key: envelope("banana", {}),
        "wrong_field_types": lambda key: envelope("pose", {"body": 7, "t": "yesterday", "position": "here"}),
        "nan": lambda key: envelope("pose", {"body": other_body(key), "t": time.time(),
                                             "position": [float("nan"), 0.0, 1.0]}),
        "truncated": lambda key: (lambda b: b[: len(b) // 2])(wire.encode(_pose(other_body(key)))),
        # Well formed, but not what the key may carry: another body's pose, or a pose where a
        # plan, a status, a command or truth belongs.
        "key_mismatch": lambda key: wire.encode(_pose(other_body(key))),
        "forged_sender": lambda key: wire.encode(wire.Command(
            target=keys.ALL, action="land", sender="mallory", t=time.time())),
    }


def fleet_keys(fleet: Fleet) -> list[str]:
    """Every concrete key the fleet uses, and one under its prefix that is none of them."""
    name = fleet.name
    out = [keys.mocap(name, r.id) for r in fleet.robots] + [keys.mocap(name, h.id) for h in fleet.humans]
    for robot in fleet.robots:
        out += [keys.plan(name, robot.id), keys.status(name, robot.id), keys.command(name, robot.id, SENDER)]
    out += [keys.command(name, keys.ALL, SENDER), keys.truth(name), keys.bridge_status(name),
            f"{keys.prefix(name)}/nonsense/{SENDER}"]
    return out


class GarbagePublisher:
    """A thread with its own zenoh session publishing garbage until :meth:`stop`."""

    def __init__(self, fleet: Fleet, *, period_s: float = 0.1, huge_every: int = 10, seed: int = 0) -> None:
        self.fleet = fleet
        self.period_s = period_s
        self.huge_every = huge_every
        self.rng = random.Random(seed)
        self.sent: Counter[str] = Counter()
        self.errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="scaffold-garbage", daemon=True)
        self._transport: Transport | None = None

    def start(self) -> "GarbagePublisher":
        self._transport = Transport.open(self.fleet.zenoh, identity="garbage")
        prefix = keys.prefix(self.fleet.name)
        for key in (keys.alive(self.fleet.name, GHOST), f"{prefix}/alive/robot/9-not-an-id"):
            self._transport.declare_token(key)
        self._thread.start()
        return self

    def _put(self, key: str, kind: str, payload: bytes) -> None:
        transport = self._transport
        if transport is None:  # closed while the thread finished its round
            return
        try:
            transport.publish_raw(key, payload)
            self.sent[kind] += 1
        except Exception:  # a zenoh hiccup must not end the campaign
            self.errors += 1

    def _run(self) -> None:
        kinds = _kinds(self.fleet, self.rng)
        names = list(kinds)
        targets = fleet_keys(self.fleet)
        rounds = 0
        next_round = time.monotonic()
        while not self._stop.is_set():
            for i, key in enumerate(targets):
                kind = names[(rounds + i) % len(names)]
                self._put(key, kind, kinds[kind](key))
            if rounds % self.huge_every == 0:
                self._put(targets[(rounds // self.huge_every) % len(targets)], "huge",
                          self.rng.randbytes(wire.MAX_PAYLOAD_BYTES + 1024))
            rounds += 1
            next_round += self.period_s
            self._stop.wait(max(0.0, next_round - time.monotonic()))

    def stop(self) -> dict[str, int]:
        """Stop publishing; what was sent, by kind."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        return dict(self.sent)
