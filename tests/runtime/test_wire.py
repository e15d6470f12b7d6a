import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scaffold_agents.runtime import wire

from tests.runtime.messages import examples


@pytest.mark.parametrize("message", examples(), ids=lambda m: m.TYPE)
def test_round_trip(message):
    decoded = wire.decode(wire.encode(message))
    assert type(decoded) is type(message)
    assert decoded == message


def test_arrays_travel_compactly():
    plan = next(m for m in examples() if isinstance(m, wire.Plan))
    payload = wire.encode(plan)
    doubles = 8 * (plan.times.size + plan.positions.size + plan.velocities.size)
    assert len(payload) < doubles + 400  # raw doubles plus a small header, not boxed floats


def _body(message):
    return msgpack.unpackb(wire.encode(message), ext_hook=wire._ext_hook, raw=False)


def _pack(envelope):
    return msgpack.packb(envelope, default=wire._pack_default, use_bin_type=True)


@pytest.mark.parametrize(
    "edit, reason",
    [
        (lambda e: e.update(v=2), "version"),
        (lambda e: e.update(v=True), "version"),
        (lambda e: e.update(type="teleport"), "type"),
        (lambda e: e.pop("body"), "envelope"),
        (lambda e: e["body"].update(t=math.nan), "schema"),
        (lambda e: e["body"].update(t=math.inf), "schema"),
        (lambda e: e["body"].update(position=[1.0, 2.0]), "schema"),
        (lambda e: e["body"].update(position=["1", 2.0, 3.0]), "schema"),
        (lambda e: e["body"].update(extra=1), "schema"),
        (lambda e: e["body"].pop("t"), "schema"),
        (lambda e: e["body"].update(body="../etc"), "schema"),
        (lambda e: e["body"].update(orientation=[0.0, 0.0, 0.0, 0.0]), "schema"),
        (lambda e: e["body"].update(seq=-1), "schema"),
    ],
)
def test_bad_pose_rejected_with_reason(edit, reason):
    envelope = _body(examples()[0])
    edit(envelope)
    with pytest.raises(wire.DecodeError) as info:
        wire.decode(_pack(envelope))
    assert info.value.reason == reason


@pytest.mark.parametrize(
    "edit",
    [
        lambda b: b.update(times=b["times"][::-1].copy()),
        lambda b: b.update(positions=b["positions"][:-1].copy()),
        lambda b: b.update(committed_until=b["made_at"] - 1),
        lambda b: b.update(times=np.full(3, np.nan)),
        lambda b: b.update(positions=np.zeros((50, 2))),
        lambda b: b.update(teb_m=[-0.1, 0.1, 0.1]),
    ],
)
def test_bad_plan_rejected(edit):
    envelope = _body(examples()[1])
    edit(envelope["body"])
    with pytest.raises(wire.DecodeError) as info:
        wire.decode(_pack(envelope))
    assert info.value.reason == "schema"


def test_expected_type_enforced():
    with pytest.raises(wire.DecodeError) as info:
        wire.decode(wire.encode(examples()[1]), wire.Pose)
    assert info.value.reason == "type"


def test_oversized_and_bad_arrays():
    with pytest.raises(wire.DecodeError) as info:
        wire.decode(b"\x00" * (wire.MAX_PAYLOAD_BYTES + 1))
    assert info.value.reason == "size"
    envelope = _body(examples()[1])
    raw = _pack(envelope)
    # Corrupt an array extension's shape so it no longer matches its data.
    ext = msgpack.ExtType(wire.ARRAY_EXT, b"d\x01\xff\xff\x00\x00" + b"\x00" * 16)
    envelope["body"]["times"] = ext
    with pytest.raises(wire.DecodeError) as info:
        wire.decode(msgpack.packb(envelope, default=wire._pack_default, use_bin_type=True))
    assert info.value.reason == "msgpack"
    assert wire.decode(raw) is not None


def _mutate(payload: bytes, data) -> bytes:
    buf = bytearray(payload)
    for _ in range(data.draw(st.integers(1, 8))):
        op = data.draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
        if not buf:
            break
        i = data.draw(st.integers(0, len(buf) - 1))
        if op == "flip":
            buf[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "insert":
            buf.insert(i, data.draw(st.integers(0, 255)))
        elif op == "delete":
            del buf[i]
        else:
            del buf[i:]
    return bytes(buf)


FUZZ_EXAMPLES = examples()


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_mutated_payloads_never_escape(data):
    original = data.draw(st.sampled_from(FUZZ_EXAMPLES))
    payload = _mutate(wire.encode(original), data)
    try:
        decoded = wire.decode(payload)
    except wire.DecodeError as exc:
        assert exc.reason in wire.DECODE_REASONS
    else:
        # A mutation may land on a value and still be valid; it must then re-encode cleanly.
        assert wire.decode(wire.encode(decoded)) == decoded


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.binary(max_size=400) | st.builds(lambda x: msgpack.packb(x), st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12)))
def test_random_payloads_never_escape(payload):
    with pytest.raises(wire.DecodeError):
        wire.decode(payload)
