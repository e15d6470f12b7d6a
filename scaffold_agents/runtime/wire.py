"""The wire format: every payload on the fleet's keys, in one place.

A payload is a msgpack map ``{"v": SCHEMA_VERSION, "type": <name>, "body": {...}}``
whose body is the fields of one pydantic model below. Numpy arrays travel as a
msgpack extension (type ``ARRAY_EXT``): one byte dtype code, one byte ndim,
ndim little-endian uint32 dimensions, then the raw little-endian data, so a
100-point trajectory is ~5 KB of doubles instead of a list of boxed floats.

Decoding is strict and total: :func:`decode` takes any bytes and returns a
valid message or raises :class:`DecodeError` with a ``reason`` from
:data:`DECODE_REASONS`. Nothing else escapes (it is fuzzed in the tests).
Times are absolute Unix seconds from the sender's clock (docs/design.md section 4).
"""

from __future__ import annotations

import math
import struct
from typing import Annotated, Any, ClassVar, Literal, Union

import msgpack
import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, WithJsonSchema, model_validator

from scaffold_agents.robot.mission import MissionMode

SCHEMA_VERSION = 1
ARRAY_EXT = 1
MAX_PAYLOAD_BYTES = 1 << 20
MAX_TRAJECTORY_POINTS = 20_000
MAX_BODIES = 1024
MAX_MAP_ENTRIES = 256

DECODE_REASONS = ("size", "msgpack", "envelope", "version", "type", "schema", "key_mismatch", "forged_sender")

Identifier = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
UnixTime = Annotated[float, Field(gt=0, lt=1e11, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=0, lt=1 << 62)]

_DTYPE_CODES: dict[int, np.dtype] = {ord("d"): np.dtype("<f8"), ord("f"): np.dtype("<f4")}
_CODE_FOR_DTYPE = {v: k for k, v in _DTYPE_CODES.items()}


class DecodeError(Exception):
    """A payload that is not a valid message; ``reason`` is one of DECODE_REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        assert reason in DECODE_REASONS
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def _float_array(shape: tuple[int | None, ...]):
    """The validator of a float64 array with the given shape (None = any length).

    Accepts numpy arrays and nested sequences; rejects NaN/inf, wrong shapes
    and non-numeric data. The stored value is a read-only C-contiguous float64 array.
    """

    def check(value: Any) -> np.ndarray:
        if isinstance(value, (str, bytes, dict)) or value is None:
            raise ValueError("must be an array of numbers")
        try:
            array = np.array(value, dtype=np.float64, copy=True)
        except (TypeError, ValueError, OverflowError):
            raise ValueError("must be an array of numbers") from None
        if array.ndim != len(shape) or any(want is not None and got != want for got, want in zip(array.shape, shape)):
            want = "x".join("N" if n is None else str(n) for n in shape)
            raise ValueError(f"must have shape {want}, got {'x'.join(map(str, array.shape)) or 'scalar'}")
        if not np.all(np.isfinite(array)):
            raise ValueError("must be finite (no NaN or infinity)")
        array.setflags(write=False)
        return array

    return check


# Fixed-size vectors are tuples (validated by pydantic-core, cheap on the 100 Hz
# paths); variable-length series are numpy arrays (compact on the wire).
def _as_tuple(value: Any) -> Any:
    # Only the container is converted; every element is still validated strictly.
    if isinstance(value, np.ndarray):
        return tuple(value.tolist()) if value.ndim == 1 else value
    return tuple(value) if isinstance(value, list) else value


def vector3(values: Any) -> tuple[float, float, float]:
    """Three numbers (a tuple, list or array) as the tuple of floats a Vector3 field holds."""
    x, y, z = values
    return float(x), float(y), float(z)


PlanState = Literal["nominal", "fallback", "grounded", "estopped"]
BodyKind = Literal["robot", "human"]
Vector3 = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat], BeforeValidator(_as_tuple)]
Quaternion = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat], BeforeValidator(_as_tuple)]
Times = Annotated[np.ndarray, BeforeValidator(_float_array((None,)))]
Points3 = Annotated[np.ndarray, BeforeValidator(_float_array((None, 3)))]


class Message(BaseModel):
    """Base of every wire message: frozen, strict, no unknown fields."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, strict=True, allow_inf_nan=False, arbitrary_types_allowed=True
    )
    TYPE: ClassVar[str]
    # The field that must equal the id in the message's key (None: no such field).
    OWNER_FIELD: ClassVar[str | None] = None

    def __eq__(self, other: object) -> bool:  # arrays compare by value
        if type(other) is not type(self):
            return NotImplemented
        for name in type(self).model_fields:
            a, b = getattr(self, name), getattr(other, name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]


class Pose(Message):
    """A rigid body seen by motion capture, at the time it was captured."""

    TYPE: ClassVar[str] = "pose"
    OWNER_FIELD: ClassVar[str | None] = "body"
    body: Identifier
    t: UnixTime
    position: Vector3
    # x, y, z, w
    orientation: Quaternion = (0.0, 0.0, 0.0, 1.0)
    velocity: Vector3 = (0.0, 0.0, 0.0)
    seq: Count = 0
    source: Annotated[str, Field(max_length=32)] = "sim"

    @model_validator(mode="after")
    def _unit_quaternion(self) -> "Pose":
        norm = math.sqrt(sum(q * q for q in self.orientation))
        if not 0.9 < norm < 1.1:
            raise ValueError(f"orientation must be a unit quaternion (norm {norm:.3f})")
        return self


class Plan(Message):
    """A robot's trajectory and tracking error bound (docs/design.md sections 3-4).

    The robot promises to track ``positions`` at ``times`` within ``teb_m`` and
    not to change the plan on ``[made_at, committed_until]``.
    """

    TYPE: ClassVar[str] = "plan"
    OWNER_FIELD: ClassVar[str | None] = "robot_id"
    robot_id: Identifier
    priority: Count
    seq: Count
    made_at: UnixTime
    committed_until: UnixTime
    times: Times
    positions: Points3
    velocities: Points3
    teb_m: Vector3
    body_radius_m: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)]
    speed_limit_mps: Annotated[float, Field(gt=0, le=50, allow_inf_nan=False)]
    goal: Vector3
    # "nominal": freshly planned; "fallback": the last valid plan kept after a planning failure;
    # "grounded": on the floor, motors off; "estopped": motors cut.
    state: PlanState = "nominal"
    # Boxed in by higher-priority tubes: ranks above every robot that is not urgent (docs/safety.md, rule 4).
    urgent: bool = False

    @model_validator(mode="after")
    def _consistent(self) -> "Plan":
        n = len(self.times)
        if not 1 <= n <= MAX_TRAJECTORY_POINTS:
            raise ValueError(f"a plan has 1..{MAX_TRAJECTORY_POINTS} points, got {n}")
        if self.positions.shape[0] != n or self.velocities.shape[0] != n:
            raise ValueError("times, positions and velocities must have the same length")
        if n > 1 and not np.all(np.diff(self.times) > 0):
            raise ValueError("times must be strictly increasing")
        if not (0 < self.times[0] < 1e11 and self.times[-1] < 1e11):
            raise ValueError("times must be Unix seconds")
        if min(self.teb_m) < 0:
            raise ValueError("teb_m must be non-negative")
        if self.committed_until < self.made_at:
            raise ValueError("committed_until must not be before made_at")
        return self


def _mission_mode(value: Any) -> Any:
    # A decoded string becomes its member; anything else but a member fails the strict check after this.
    if isinstance(value, str) and not isinstance(value, MissionMode):
        try:
            return MissionMode(value)
        except ValueError:
            raise ValueError(f"{value[:32]!r} is not a mission mode ({', '.join(MissionMode)})") from None
    return value


# The mission's modes (robot/mission.py), one list for both so they cannot drift; on the wire, the members'
# strings (a str enum packs as its string); its JSON schema the strings inline, as when it was a Literal.
Mode = Annotated[MissionMode, BeforeValidator(_mission_mode),
                 WithJsonSchema({"enum": [mode.value for mode in MissionMode], "title": "Mode", "type": "string"})]


class Status(Message):
    """A robot's health, for operators, the recorder and the report."""

    TYPE: ClassVar[str] = "status"
    OWNER_FIELD: ClassVar[str | None] = "robot_id"
    robot_id: Identifier
    t: UnixTime
    mode: Mode
    position: Vector3
    goal: Vector3
    goal_reached: bool = False
    battery_v: NonNegative = 0.0
    link_quality: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.0
    plan_ms: NonNegative = 0.0
    predict_ms: NonNegative = 0.0
    replan_hz: NonNegative = 0.0
    connect_s: NonNegative = 0.0  # the drone link's last connect, open to parameters downloaded; 0: not yet
    plan_failures: Count = 0
    tracking_period_p99_ms: NonNegative = 0.0
    tracking_period_max_ms: NonNegative = 0.0  # the longest gap between ticks: a stall
    tracking_error_m: Vector3 = (0.0, 0.0, 0.0)
    teb_violations: Count = 0
    message_ages_ms: Annotated[dict[Identifier, NonNegative], Field(max_length=MAX_MAP_ENTRIES)] = {}
    rejected: Annotated[dict[Annotated[str, Field(max_length=64)], Count], Field(max_length=MAX_MAP_ENTRIES)] = {}
    human_beta: Annotated[dict[Identifier, NonNegative], Field(max_length=MAX_MAP_ENTRIES)] = {}
    detail: Annotated[str, Field(max_length=256)] = ""


class Command(Message):
    """An operator's order to one robot (``target`` = its id) or to all (``"all"``)."""

    TYPE: ClassVar[str] = "command"
    OWNER_FIELD: ClassVar[str | None] = "target"
    target: Identifier
    action: Literal["takeoff", "land", "goto", "estop"]
    sender: Identifier
    t: UnixTime
    seq: Count = 0
    goal: Vector3 | None = None

    @model_validator(mode="after")
    def _goal(self) -> "Command":
        if (self.action == "goto") != (self.goal is not None):
            raise ValueError("goto needs a goal, and only goto has one")
        return self


class Truth(Message):
    """Ground truth from the simulated lab, for scoring only (never for control)."""

    TYPE: ClassVar[str] = "truth"
    t: UnixTime
    ids: Annotated[list[Identifier], Field(max_length=MAX_BODIES)]
    kinds: Annotated[list[BodyKind], Field(max_length=MAX_BODIES)]
    positions: Points3
    velocities: Points3
    radii: Times
    motors_on: Annotated[list[bool], Field(max_length=MAX_BODIES)]

    @model_validator(mode="after")
    def _consistent(self) -> "Truth":
        n = len(self.ids)
        if not (len(self.kinds) == len(self.motors_on) == n == self.positions.shape[0]
                == self.velocities.shape[0] == self.radii.shape[0]):
            raise ValueError("ids, kinds, positions, velocities, radii and motors_on must have the same length")
        return self


BridgeState = Literal["connecting", "learning", "resyncing", "streaming", "stalled", "stopped"]
ShortText = Annotated[str, Field(max_length=64)]


class MocapStatus(Message):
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
    bodies_tracked: Annotated[list[Identifier], Field(max_length=MAX_BODIES)] = []
    bodies_lost: Annotated[list[Identifier], Field(max_length=MAX_BODIES)] = []
    bodies_never_seen: Annotated[list[Identifier], Field(max_length=MAX_BODIES)] = []
    unknown_bodies: Annotated[dict[ShortText, Count], Field(max_length=MAX_MAP_ENTRIES)] = {}
    invalid_samples: Count = 0
    velocity_resets: Count = 0
    detail: Annotated[str, Field(max_length=256)] = ""


MESSAGE_TYPES: dict[str, type[AnyMessage]] = {
    cls.TYPE: cls for cls in (Pose, Plan, Status, Command, Truth, MocapStatus)
}
AnyMessage = Union[Pose, Plan, Status, Command, Truth, MocapStatus]


def _pack_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value, dtype=np.float64)
        header = struct.pack(f"<BB{array.ndim}I", _CODE_FOR_DTYPE[array.dtype], array.ndim, *array.shape)
        return msgpack.ExtType(ARRAY_EXT, header + array.tobytes())
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot encode {type(value).__name__}")


def encode(message: Message) -> bytes:
    """Encode a message as its msgpack envelope."""
    body = {name: getattr(message, name) for name in type(message).model_fields}
    return msgpack.packb(
        {"v": SCHEMA_VERSION, "type": message.TYPE, "body": body}, default=_pack_default, use_bin_type=True
    )


def _ext_hook(code: int, data: bytes) -> np.ndarray:
    # Any failure here surfaces as a msgpack error carrying our message.
    if code != ARRAY_EXT:
        raise ValueError(f"unknown extension type {code}")
    if len(data) < 2:
        raise ValueError("truncated array header")
    dtype = _DTYPE_CODES.get(data[0])
    ndim = data[1]
    if dtype is None or not 1 <= ndim <= 3 or len(data) < 2 + 4 * ndim:
        raise ValueError("bad array header")
    shape = struct.unpack_from(f"<{ndim}I", data, 2)
    count = math.prod(shape)
    start = 2 + 4 * ndim
    if count * dtype.itemsize != len(data) - start:
        raise ValueError("array size does not match its shape")
    return np.frombuffer(data, dtype=dtype, offset=start).reshape(shape)


def decode(payload: bytes | bytearray | memoryview, expected: type[Message] | None = None) -> AnyMessage:
    """Decode a payload into a validated message, or raise DecodeError.

    ``expected`` restricts the accepted type (a Plan on a mocap key is rejected).
    """
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise DecodeError("envelope", f"payload must be bytes, not {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise DecodeError("size", f"{len(payload)} bytes is over the {MAX_PAYLOAD_BYTES}-byte limit")
    try:
        data = msgpack.unpackb(
            bytes(payload),
            raw=False,
            strict_map_key=True,
            ext_hook=_ext_hook,
            max_array_len=MAX_BODIES * 4,
            max_map_len=MAX_MAP_ENTRIES * 2,
            max_ext_len=MAX_PAYLOAD_BYTES,
        )
    except Exception as exc:  # msgpack raises many types; all mean "not a payload"
        raise DecodeError("msgpack", f"not valid msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or set(data) != {"v", "type", "body"}:
        raise DecodeError("envelope", "expected a map with exactly v, type and body")
    version, type_name, body = data["v"], data["type"], data["body"]
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError("version", f"schema version {version!r} is not {SCHEMA_VERSION}")
    cls = MESSAGE_TYPES.get(type_name) if isinstance(type_name, str) else None
    if cls is None:
        raise DecodeError("type", f"unknown message type {type_name!r}")
    if expected is not None and cls is not expected:
        raise DecodeError("type", f"expected {expected.TYPE}, got {type_name}")
    if not isinstance(body, dict):
        raise DecodeError("envelope", "body must be a map")
    try:
        return cls.model_validate(body)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        where = ".".join(str(p) for p in first["loc"]) or type_name
        raise DecodeError("schema", f"{type_name}.{where}: {first['msg']}") from None
    except Exception as exc:  # a validator tripping on something exotic is still a bad payload
        raise DecodeError("schema", f"{type_name}: {type(exc).__name__}: {exc}") from None
