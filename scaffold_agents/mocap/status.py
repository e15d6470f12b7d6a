"""The bridge's own health: one ``wire.MocapStatus`` per second on
``keys.bridge_status(fleet, name)``, a liveliness token on ``keys.alive_bridge``,
and a console line."""

from __future__ import annotations

from typing import cast

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.wire import MocapStatus


def status_key(fleet: str, bridge: str = "mocap") -> str:
    return keys.bridge_status(fleet, bridge)


def alive_key(fleet: str, bridge: str = "mocap") -> str:
    return keys.alive_bridge(fleet, bridge)


def decode_status(payload: bytes | bytearray | memoryview) -> MocapStatus:
    """Decode a status payload strictly (``wire.DecodeError`` otherwise)."""
    return cast(MocapStatus, wire.decode(payload, MocapStatus))  # decode checks the type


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
