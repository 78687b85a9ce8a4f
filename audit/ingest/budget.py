"""What one message and one topic may demand of the reader, checked against the bytes present.

A log's embedded definitions are as hostile as its bytes: rosbags generates one line of decoder
source per element of a fixed array of strings or messages (`string[2147483647]` is two billion
lines, about 1 ms an element here) and allocates what a definition declares. So a type is
priced from its field definitions before rosbags generates anything for it, and every message
is weighed before it is decoded. The limits are documented in docs/log-contract.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

MAX_MESSAGE_BYTES = 64 << 20  # one message larger than this is skipped, with a warning
MAX_TOPIC_BYTES = 4 << 30  # a topic is read up to this many bytes, the rest cut with a warning
MAX_UNROLLED_ELEMENTS = 512  # fixed-array elements of strings or messages, over a type's tree

_PRIMITIVE_BYTES = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "float32": 4,
    "int64": 8,
    "uint64": 8,
    "float64": 8,
    "string": 4,  # its length prefix
    "wstring": 4,
}
_BASE, _NAME, _ARRAY = 1, 2, 3  # rosbags' Nodetype values; 4 (SEQUENCE) costs its u32 prefix


@dataclass(frozen=True)
class Layout:
    """What a type's definition demands: the fewest bytes one message can have (alignment
    ignored, so a lower bound) and the array elements rosbags would unroll into code."""

    min_bytes: int
    unrolled: int


def layout(fielddefs: Any, typename: str) -> Layout:
    """The `Layout` of `typename` in a typestore's `fielddefs`, without unrolling anything
    (a recursive or undefined type counts as empty: rosbags reports those itself)."""
    sizes: dict[str, int] = {}
    unrolled: dict[str, int] = {}

    def node(desc: Any, in_type: str) -> int:
        kind = int(desc[0])
        if kind == _BASE:
            return _PRIMITIVE_BYTES.get(str(desc[1][0]), 0)
        if kind == _NAME:
            return message(str(desc[1]))
        if kind == _ARRAY:
            sub, count = desc[1]
            if int(sub[0]) == _NAME or (
                int(sub[0]) == _BASE and sub[1][0] in ("string", "wstring")
            ):
                unrolled[in_type] = unrolled.get(in_type, 0) + int(count)
            return int(count) * node(sub, in_type)
        return 4  # a sequence: its length prefix; it may be empty

    def message(name: str) -> int:
        if name in sizes:
            return sizes[name]
        sizes[name] = 0  # while it is walked: a cycle adds nothing
        defs = fielddefs.get(name)
        fields = defs[1] if defs is not None else []
        sizes[name] = sum(node(desc, name) for _, desc in fields)
        return sizes[name]

    return Layout(message(typename), sum(unrolled.values()))


def refusal(fielddefs: Any, typename: str) -> tuple[Layout, str]:
    """The type's `Layout` and why no message of it is decoded ("" when it may be)."""
    shape = layout(fielddefs, typename)
    if shape.unrolled > MAX_UNROLLED_ELEMENTS:
        return shape, (
            f"type {typename} declares {shape.unrolled} fixed-array elements of strings or "
            f"messages (limit {MAX_UNROLLED_ELEMENTS}); not decoded"
        )
    if shape.min_bytes > MAX_MESSAGE_BYTES:
        return shape, (
            f"type {typename} declares at least {shape.min_bytes} bytes a message, over the "
            f"message limit of {MAX_MESSAGE_BYTES >> 20} MiB; not decoded"
        )
    return shape, ""
