"""How wire messages look in the flight log: JSON bodies described by JSON Schemas.

MCAP viewers (Foxglove, ``mcap cat``, PlotJuggler) understand the ``json``
message encoding with a ``jsonschema`` schema, so every message is logged as
the JSON object of its pydantic fields (numpy arrays become nested lists) and
every channel carries the schema pydantic derives from the model. A Plan's
first position is then ``scaffold/lab/robot/cf1/plan.positions[0][0]`` in
Foxglove's plot panel, with no custom decoder.

Schemas are draft 2020-12 but avoid ``prefixItems`` (fixed-length vectors are
written as ``items`` + ``minItems``/``maxItems``) because some viewers read
only the older array keywords.
"""

from __future__ import annotations

import functools
import json
from typing import Any, get_args

import numpy as np
from pydantic.json_schema import GenerateJsonSchema

from scaffold_agents.runtime import wire

SCHEMA_PREFIX = "scaffold."
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

_NUMBER_LIST = {"type": "array", "items": {"type": "number"}}
_POINTS3 = {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}}

# Schemas of the recorder's own channels (not wire messages).
LIVELINESS_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "Liveliness",
    "description": "A robot's liveliness token appeared (alive) or vanished, as the recorder saw it.",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "receive time, Unix s"},
        "key": {"type": "string"},
        "robot_id": {"type": "string"},
        "alive": {"type": "boolean"},
    },
    "required": ["t", "key", "robot_id", "alive"],
    "additionalProperties": False,
}

RECORDER_STATS_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "RecorderStats",
    "description": "The recorder's running totals: messages received, written, dropped, rejected per reason.",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "received": {"type": "integer"},
        "written": {"type": "integer"},
        "dropped": {"type": "integer", "description": "valid messages lost because the writer fell behind"},
        "rejected": {"type": "object", "additionalProperties": {"type": "integer"},
                     "description": "invalid messages per reason (wire.DECODE_REASONS, key, handler)"},
        "cpu_s": {"type": "number", "description": "recorder process CPU time so far"},
    },
    "required": ["t", "received", "written", "dropped", "rejected", "cpu_s"],
    "additionalProperties": False,
}


class _ArraysAsLists(GenerateJsonSchema):
    # numpy fields are arbitrary types to pydantic; their real shape is patched in below.
    def is_instance_schema(self, schema: Any) -> dict[str, Any]:
        return {"type": "array"}


def _flatten_prefix_items(node: Any) -> Any:
    if isinstance(node, dict):
        node = {k: _flatten_prefix_items(v) for k, v in node.items()}
        prefix = node.pop("prefixItems", None)
        if prefix is not None:
            kinds = {json.dumps(item, sort_keys=True) for item in prefix}
            node["items"] = prefix[0] if len(kinds) == 1 else {}
            node.setdefault("minItems", len(prefix))
            node.setdefault("maxItems", len(prefix))
        return node
    if isinstance(node, list):
        return [_flatten_prefix_items(v) for v in node]
    return node


@functools.cache
def message_schema(cls: type[wire.Message]) -> dict[str, Any]:
    """The JSON Schema of ``cls``'s logged JSON body."""
    schema = cls.model_json_schema(schema_generator=_ArraysAsLists)
    times_validator = get_args(wire.Times)[1]
    points_validator = get_args(wire.Points3)[1]
    for name, field in cls.model_fields.items():
        if times_validator in field.metadata:
            shape = _NUMBER_LIST
        elif points_validator in field.metadata:
            shape = _POINTS3
        else:
            continue
        schema["properties"][name] = {**schema["properties"][name], **shape}
    schema = _flatten_prefix_items(schema)
    schema["$schema"] = JSON_SCHEMA_DIALECT
    return schema


def schema_name(cls: type[wire.Message]) -> str:
    return SCHEMA_PREFIX + cls.__name__


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot log {type(value).__name__} as JSON")


_dumps = json.JSONEncoder(default=_json_default, separators=(",", ":"), allow_nan=False).encode


def message_json(message: wire.Message) -> bytes:
    """The logged JSON body of a message (its fields; arrays as lists)."""
    return _dumps({name: getattr(message, name) for name in type(message).model_fields}).encode()


def plain_json(value: dict[str, Any]) -> bytes:
    return _dumps(value).encode()


def publish_time(message: wire.Message) -> float | None:
    """The message's own time (sender's clock), if it has one."""
    if isinstance(message, wire.Plan):
        return message.made_at
    return getattr(message, "t", None)


def sequence(message: wire.Message) -> int:
    """The sender's sequence number where the message has one (MCAP's field is uint32)."""
    return int(getattr(message, "seq", 0)) & 0xFFFFFFFF
