import json

import numpy as np
import pytest

from scaffold_agents.record import schemas
from scaffold_agents.runtime import wire
from tests.record.jsonschema_check import errors
from tests.runtime.messages import examples


@pytest.mark.parametrize("message", examples(), ids=lambda m: m.TYPE)
def test_logged_json_matches_its_schema_and_decodes_back(message):
    schema = schemas.message_schema(type(message))
    body = json.loads(schemas.message_json(message))
    assert errors(body, schema) == []
    assert type(message).model_validate(body) == message


def test_arrays_are_described_as_nested_number_lists():
    plan = schemas.message_schema(wire.Plan)["properties"]
    assert plan["times"]["items"] == {"type": "number"}
    assert plan["positions"]["items"] == {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
    assert plan["teb_m"]["minItems"] == plan["teb_m"]["maxItems"] == 3
    truth = schemas.message_schema(wire.Truth)["properties"]
    assert truth["radii"]["items"] == {"type": "number"}
    assert "prefixItems" not in json.dumps(schemas.message_schema(wire.Pose))


def test_schema_rejects_what_the_model_rejects():
    pose = json.loads(schemas.message_json(examples()[0]))
    schema = schemas.message_schema(wire.Pose)
    assert errors({**pose, "position": [1.0, 2.0]}, schema)
    assert errors({**pose, "extra": 1}, schema)
    assert errors({k: v for k, v in pose.items() if k != "t"}, schema)


def test_publish_time_and_sequence():
    pose, plan, status, *_ = examples()
    assert schemas.publish_time(plan) == plan.made_at and schemas.publish_time(pose) == pose.t
    assert schemas.sequence(pose) == 7 and schemas.sequence(status) == 0
    big = pose.model_copy(update={"seq": (1 << 40) + 5})
    assert schemas.sequence(big) == 5  # MCAP's sequence is 32 bits: wraps


def test_message_json_has_no_numpy_left():
    plan = examples()[1]
    body = json.loads(schemas.message_json(plan))
    assert np.allclose(body["positions"], plan.positions) and isinstance(body["times"][0], float)
