"""Tables of contents (TOCs): the log variables and parameters a Crazyflie exposes.

cflib downloads each TOC item by item (``GET_ITEM_V2``: ``[2, id u16, type,
group\\0, name\\0]``) unless it finds a cache file named after the TOC's CRC
(``GET_INFO_V2``), so the CRC here is derived from the contents: any change
to a table invalidates every client's cache.

Type codes are the firmware's, as cflib decodes them:

* log: 1 uint8, 2 uint16, 3 uint32, 4 int8, 5 int16, 6 int32, 7 float, 8 FP16
* param: bits 0-1 size (1, 2, 4, 8 bytes), bit 2 float, bit 3 unsigned,
  0x40 read-only; 0x08 uint8, 0x09 uint16, 0x0A uint32, 0x00 int8,
  0x01 int16, 0x02 int32, 0x06 float. The "extended" bit 0x10 is never set,
  so cflib never asks for persistent-storage types.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Callable, Generic, Sequence, TypeVar

LOG_FORMATS: dict[int, str] = {1: "B", 2: "H", 3: "I", 4: "b", 5: "h", 6: "i", 7: "f", 8: "e"}
PARAM_FORMATS: dict[int, str] = {
    0x08: "B", 0x09: "H", 0x0A: "I", 0x0B: "Q",
    0x00: "b", 0x01: "h", 0x02: "i", 0x03: "q",
    0x05: "e", 0x06: "f", 0x07: "d",
}
PARAM_READ_ONLY = 0x40

# Firmware limit on a TOC item's names: len(group) + len(name) + 2 <= 26.
MAX_NAME_BYTES = 26

_INT_RANGES: dict[str, tuple[int, int]] = {
    "B": (0, 0xFF), "H": (0, 0xFFFF), "I": (0, 0xFFFFFFFF), "Q": (0, 0xFFFFFFFFFFFFFFFF),
    "b": (-0x80, 0x7F), "h": (-0x8000, 0x7FFF), "i": (-0x80000000, 0x7FFFFFFF),
    "q": (-0x8000000000000000, 0x7FFFFFFFFFFFFFFF),
}
_FP16_MAX = 65504.0


def coerce(value: float, fmt: str) -> float | int:
    """``value`` as the C type behind struct format ``fmt``: truncated toward zero and
    saturated for integers (the firmware casts; saturating keeps garbage out of the
    log), saturated for FP16, NaN mapped to 0 for integers."""
    if fmt in _INT_RANGES:
        lo, hi = _INT_RANGES[fmt]
        if isinstance(value, float):
            if math.isnan(value):
                return 0
            if math.isinf(value):
                return hi if value > 0 else lo
        return min(hi, max(lo, int(value)))
    if fmt == "e":
        value = float(value)
        if math.isnan(value):
            return value
        return min(_FP16_MAX, max(-_FP16_MAX, value))
    return float(value)


@dataclass(frozen=True)
class TocItem:
    ident: int
    group: str
    name: str
    type_code: int

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


Item = TypeVar("Item", bound=TocItem)


class Toc(Generic[Item]):
    """An ordered table; ids are positions."""

    def __init__(self, items: Sequence[Item]) -> None:
        self.items: list[Item] = list(items)
        self.by_name: dict[str, Item] = {}
        for index, item in enumerate(self.items):
            if item.ident != index:
                raise ValueError(f"TOC item {item.full_name} has id {item.ident}, expected {index}")
            if len(item.group) + len(item.name) + 2 > MAX_NAME_BYTES:
                raise ValueError(f"TOC item {item.full_name} is longer than the firmware allows")
            if item.full_name in self.by_name:
                raise ValueError(f"TOC item {item.full_name} appears twice")
            self.by_name[item.full_name] = item
        self._item_replies = [
            struct.pack("<BHB", 2, item.ident, item.type_code)
            + item.group.encode("ascii") + b"\0" + item.name.encode("ascii") + b"\0"
            for item in self.items
        ]
        digest = b"".join(self._item_replies)
        self.crc = zlib.crc32(digest) & 0xFFFFFFFF

    def __len__(self) -> int:
        return len(self.items)

    def item_reply(self, ident: int) -> bytes | None:
        """The ``GET_ITEM_V2`` reply payload for ``ident``, or None if there is no such item."""
        if 0 <= ident < len(self._item_replies):
            return self._item_replies[ident]
        return None


@dataclass(frozen=True)
class LogVariable(TocItem):
    """A log variable; ``read`` returns its current value from the drone."""

    read: Callable[[], float] = lambda: 0.0

    @property
    def fmt(self) -> str:
        return LOG_FORMATS[self.type_code]


@dataclass(frozen=True)
class Parameter(TocItem):
    """A parameter with its default; ``on_set`` runs after a successful write."""

    default: float = 0
    on_set: Callable[[float], None] | None = None

    @property
    def fmt(self) -> str:
        return PARAM_FORMATS[self.type_code & 0x0F]

    @property
    def read_only(self) -> bool:
        return bool(self.type_code & PARAM_READ_ONLY)

    @property
    def size(self) -> int:
        return struct.calcsize("<" + self.fmt)
