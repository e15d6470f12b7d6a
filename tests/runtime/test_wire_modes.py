"""The mission's modes on the wire: the enum's strings, byte for byte what the wire carried before it."""

from __future__ import annotations

import msgpack
import pytest

from scaffold_agents.record import schemas
from scaffold_agents.robot.mission import MISSION_ENDED, MissionMode
from scaffold_agents.runtime import wire

# The wire's modes as they were spelled when they were a Literal: the format other processes (and recorded
# runs) rely on.
WIRE_MODES = ("starting", "connecting", "grounded", "taking_off", "flying", "holding", "landing",
              "landed", "estopped", "failed")
T = 1_700_000_000.0


def _status(mode) -> wire.Status:
    return wire.Status(robot_id="cf1", t=T, mode=mode, position=(1.0, 1.0, 1.0), goal=(5.0, 3.0, 0.0))


def test_the_enum_has_exactly_the_wire_strings():
    assert [m.value for m in MissionMode] == list(WIRE_MODES)
    assert MISSION_ENDED == {"landed", "estopped", "failed"}


@pytest.mark.parametrize("mode", WIRE_MODES)
def test_a_status_encodes_its_mode_as_the_plain_string(mode):
    payload = wire.encode(_status(MissionMode(mode)))
    body = msgpack.unpackb(payload, raw=False)["body"]
    assert type(body["mode"]) is str and body["mode"] == mode
    # The bytes are those of the same map with a plain str, as before the enum.
    plain = {name: getattr(_status(mode), name) for name in wire.Status.model_fields} | {"mode": mode}
    assert payload == msgpack.packb({"v": wire.SCHEMA_VERSION, "type": "status", "body": plain},
                                    default=wire._pack_default, use_bin_type=True)


@pytest.mark.parametrize("mode", WIRE_MODES)
def test_a_decoded_mode_is_the_member(mode):
    decoded = wire.decode(wire.encode(_status(mode)), expected=wire.Status)
    assert decoded.mode is MissionMode(mode) and decoded.mode == mode


def test_a_mode_that_is_not_one_is_a_schema_error():
    payload = msgpack.packb({"v": wire.SCHEMA_VERSION, "type": "status",
                             "body": {"robot_id": "cf1", "t": T, "mode": "hovering", "position": [1.0, 1.0, 1.0],
                                      "goal": [5.0, 3.0, 0.0]}}, use_bin_type=True)
    with pytest.raises(wire.DecodeError) as caught:
        wire.decode(payload)
    assert caught.value.reason == "schema" and "mode" in str(caught.value)
    for wrong in (3, b"flying", None):
        with pytest.raises(ValueError):
            _status(wrong)


def test_a_status_as_json_carries_the_string():
    assert '"mode":"landed"' in _status(MissionMode.LANDED).model_dump_json()


def test_the_logged_schema_of_the_mode_is_the_inline_list_it_was():
    schema = schemas.message_schema(wire.Status)
    assert schema["properties"]["mode"] == {"enum": list(WIRE_MODES), "title": "Mode", "type": "string"}
    assert "$defs" not in schema
