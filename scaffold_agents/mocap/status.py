"""The bridge's own health: one message per second on a status key, and a console line.

The fleet's wire format has no message for a mocap bridge yet, so this
module defines it the way :mod:`scaffold_agents.runtime.wire` defines the
others (a frozen strict pydantic model, the same msgpack envelope
``{"v", "type": "mocap_status", "body"}``), ready to move into wire.py. Its
key, until keys.py has one, is ``scaffold/<fleet>/bridge/<name>/status``, and
the bridge holds a liveliness token on ``scaffold/<fleet>/alive/bridge/<name>``.
Until keys.parse knows these layouts, a subscriber through
``Transport.subscribe`` rejects them (reason "key"); read them with a plain
zenoh subscriber and :func:`decode_status`.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

import msgpack
from pydantic import Field, ValidationError

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.wire import Count, Identifier, NonNegative, UnixTime

BridgeState = Literal["connecting", "learning", "resyncing", "streaming", "stalled", "stopped"]
ShortText = Annotated[str, Field(max_length=64)]


class MocapStatus(wire.Message):
    """A mocap bridge's health (counters are totals since the bridge started)."""

    TYPE: ClassVar[str] = "mocap_status"
    OWNER_FIELD: ClassVar[str | None] = "bridge"
    bridge: Identifier
    t: UnixTime
    system: Annotated[str, Field(max_length=32)]
    host: Annotated[str, Field(max_length=128)]
    state: BridgeState
    frame_rate_hz: NonNegative = 0.0  # frames received per second over the last status period
    expected_rate_hz: NonNegative = 0.0  # the rate the fleet file (or --rate-hz) declares
    frame_period_ms: NonNegative = 0.0  # the learned frame period (0 while learning)
    frames: Count = 0
    dropped_frames: Count = 0  # estimated from the arrival rhythm
    gaps: Count = 0  # breaks in the rhythm that held frames back
    held_frames: Count = 0  # frames not published because their time could not be trusted
    repeated_frames: Count = 0  # the previous frame again (every body bit-identical): skipped
    reconnects: Count = 0
    capture_latency_ms: NonNegative = 0.0  # declared: camera exposure -> frame delivered
    age_p50_ms: NonNegative = 0.0  # capture -> Pose on Zenoh, last status period
    age_p99_ms: NonNegative = 0.0
    processing_p99_ms: NonNegative = 0.0  # frame delivered -> last Pose of it published
    poses: Count = 0
    bodies_tracked: Annotated[list[Identifier], Field(max_length=wire.MAX_BODIES)] = []
    bodies_lost: Annotated[list[Identifier], Field(max_length=wire.MAX_BODIES)] = []
    bodies_never_seen: Annotated[list[Identifier], Field(max_length=wire.MAX_BODIES)] = []
    unknown_bodies: Annotated[dict[ShortText, Count], Field(max_length=wire.MAX_MAP_ENTRIES)] = {}
    invalid_samples: Count = 0
    velocity_resets: Count = 0
    detail: Annotated[str, Field(max_length=256)] = ""


def status_key(fleet: str, bridge: str = "mocap") -> str:
    """``scaffold/<fleet>/bridge/<name>/status`` (not yet in keys.py)."""
    return f"{keys.prefix(fleet)}/bridge/{bridge}/status"


def alive_key(fleet: str, bridge: str = "mocap") -> str:
    """``scaffold/<fleet>/alive/bridge/<name>`` (not yet in keys.py)."""
    return f"{keys.prefix(fleet)}/alive/bridge/{bridge}"


def decode_status(payload: bytes | bytearray | memoryview) -> MocapStatus:
    """Decode a status payload strictly; raise wire.DecodeError like wire.decode does."""
    if len(payload) > wire.MAX_PAYLOAD_BYTES:
        raise wire.DecodeError("size", f"{len(payload)} bytes")
    try:
        data = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:
        raise wire.DecodeError("msgpack", f"not valid msgpack ({type(exc).__name__})") from None
    if not isinstance(data, dict) or set(data) != {"v", "type", "body"}:
        raise wire.DecodeError("envelope", "expected a map with exactly v, type and body")
    if data["v"] != wire.SCHEMA_VERSION:
        raise wire.DecodeError("version", f"schema version {data['v']!r}")
    if data["type"] != MocapStatus.TYPE:
        raise wire.DecodeError("type", f"expected {MocapStatus.TYPE}, got {data['type']!r}")
    if not isinstance(data["body"], dict):
        raise wire.DecodeError("envelope", "body must be a map")
    try:
        return MocapStatus.model_validate(data["body"])
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        raise wire.DecodeError("schema", f"{'.'.join(map(str, first['loc']))}: {first['msg']}") from None


def console_line(status: MocapStatus) -> str:
    """The one-line summary the bridge prints every status period."""
    parts = [f"mocap {status.system}@{status.host or '-'} {status.state}",
             f"{status.frame_rate_hz:.1f} Hz (expected {status.expected_rate_hz:g})"]
    if status.frame_period_ms:
        parts.append(f"period {status.frame_period_ms:.2f} ms")
    parts.append(f"dropped {status.dropped_frames}, held {status.held_frames}")
    parts.append(f"age p50 {status.age_p50_ms:.1f} / p99 {status.age_p99_ms:.1f} ms "
                 f"(declared latency {status.capture_latency_ms:g} ms)")
    total = len(status.bodies_tracked) + len(status.bodies_lost) + len(status.bodies_never_seen)
    bodies = f"bodies {len(status.bodies_tracked)}/{total}"
    if status.bodies_lost:
        bodies += " lost: " + " ".join(status.bodies_lost)
    if status.bodies_never_seen:
        bodies += " never seen: " + " ".join(status.bodies_never_seen)
    parts.append(bodies)
    if status.unknown_bodies:
        top = sorted(status.unknown_bodies.items(), key=lambda kv: -kv[1])[:5]
        parts.append("ignored: " + " ".join(f"{name}({count})" for name, count in top))
    if status.reconnects:
        parts.append(f"reconnects {status.reconnects}")
    if status.detail:
        parts.append(status.detail)
    return ", ".join(parts)
