"""A minimal Foxglove WebSocket client for the tests: subscribe to a topic, decode its protobuf messages.

The protocol (subprotocol ``foxglove.sdk.v1``): the server sends ``serverInfo`` and ``advertise``
(JSON, each channel with its schema); the client sends ``subscribe``; each message then arrives as
a binary frame: opcode 1, subscription id (u32 LE), log time (u64 LE, ns), the encoded message.
"""

from __future__ import annotations

import base64
import json
import struct
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 1


def _message_class(schema_name: str, schema_b64: str):
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def receive(url: str, topic: str, count: int, timeout_s: float = 10.0) -> list[tuple[float, object]]:
    """``count`` decoded messages of ``topic`` as (receive time, protobuf message); fewer if time runs out."""
    deadline = time.monotonic() + timeout_s
    got: list[tuple[float, object]] = []
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout_s) as ws:
        decoder = None
        while len(got) < count and time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=max(0.05, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise" and decoder is None:
                    for channel in op["channels"]:
                        if channel["topic"] == topic:
                            decoder = _message_class(channel["schemaName"], channel["schema"])
                            ws.send(json.dumps({"op": "subscribe",
                                                "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
                continue
            if frame[0] == MESSAGE_DATA and decoder is not None:
                (subscription,) = struct.unpack_from("<I", frame, 1)
                if subscription == 1:
                    got.append((time.time(), decoder.FromString(frame[13:])))
    return got
