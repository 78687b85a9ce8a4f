"""sensor_msgs/CompressedImage payloads cut straight from the serialized bytes.

A compressed image is a header, a format string and the payload. rosbags would build a
message and copy the payload into a numpy array, which ingest then copies into bytes again;
here the header and format are walked once per layout (a `Template`) and every later message
whose lengths and strings are the template's has its payload sliced out of the raw bytes,
once. A message that does not fit is decoded by rosbags, as before. Nothing is decoded into
pixels here: `CameraFrames` decodes in batches, when a model asks.
"""

from __future__ import annotations

import struct
from typing import Any

from audit.ingest import decode as dec
from audit.ingest.container import Decode, brief
from audit.ingest.template import CDR_LE, CDR_SLACK, Misfit, Template, Walker, leaf_type

TYPE = "sensor_msgs/msg/CompressedImage"
_U32 = struct.Struct("<I")
_STAMP = ("header.stamp.sec", "header.stamp.nanosec")


def fits(fielddefs: Any) -> bool:
    """Header, format and data in that order, as the template walks them."""
    defs = fielddefs.get(TYPE)
    if defs is None or [f[0] for f in defs[1]] != ["header", "format", "data"]:
        return False
    data = dict(defs[1])["data"]
    byte_seq = int(data[0]) == 4 and int(data[1][0][0]) == 1 and data[1][0][1][0] == "uint8"
    return byte_seq and all(leaf_type(fielddefs, TYPE, p) is not None for p in _STAMP)


class FastImageAcc(dec.ImageAcc):
    """`ImageAcc` of compressed images that reads the payloads from the raw bytes."""

    def __init__(self, store: Any, ros1: bool) -> None:
        super().__init__(compressed=True)
        self.store = store
        self.ros1 = ros1
        self.template: tuple[Template, int, str] | None = None  # header+format, data offset
        self.walks = 0
        self.fast = 0
        self.slow = 0
        self.failed = 0
        self.first_failure = ""

    def push(self, raw: bytes, receive_ns: int, decode: Decode) -> None:
        cut = self._cut(raw)
        if cut is not None:
            self.fast += 1
            data, fmt, stamp = cut
            self.add_compressed(data, fmt, stamp if stamp > 0 else receive_ns)
            return
        self.slow += 1
        try:
            msg = decode(raw)
        except Exception as err:  # a message that does not decode costs that message only
            self.failed += 1
            self.first_failure = self.first_failure or brief(err)
            return
        self.add(msg, receive_ns)

    def flush(self) -> None:
        """Nothing is held back (each payload is kept as it is read)."""

    def _cut(self, raw: bytes) -> tuple[bytes, str, int] | None:
        if not self.ros1 and raw[:2] != CDR_LE:
            return None
        if self.template is None or not _matches(self.template[0], raw):
            if self.walks >= 8:
                return None
            self.walks += 1
            self.template = self._walk(raw)
            if self.template is None:
                return None
        tpl, data_off, fmt = self.template
        if data_off + 4 > len(raw):
            return None
        (n,) = _U32.unpack_from(raw, data_off)
        end = data_off + 4 + n
        if end > len(raw) or (len(raw) != end if self.ros1 else len(raw) - end > CDR_SLACK):
            return None
        sec_off, sec_type = tpl.leaves[_STAMP[0]]
        nsec_off, _ = tpl.leaves[_STAMP[1]]
        sec = int.from_bytes(raw[sec_off : sec_off + 4], "little", signed=sec_type != "<u4")
        nsec = int.from_bytes(raw[nsec_off : nsec_off + 4], "little")
        return raw[data_off + 4 : end], fmt, sec * 1_000_000_000 + nsec

    def _walk(self, raw: bytes) -> tuple[Template, int, str] | None:
        walker = Walker(self.store.fielddefs, raw, self.ros1)
        tpl = Template()
        try:
            fields = self.store.fielddefs[TYPE][1]
            pos = walker.node(fields[0][1], 0 if self.ros1 else 4, "header", tpl, 0)
            pos = walker.node(fields[1][1], pos, "format", tpl, 0)
        except Misfit:
            return None
        fmt = tpl.strings[-1][1]
        text = (fmt if self.ros1 else fmt[:-1]).decode()
        return tpl, walker.align(pos, 4), text


def _matches(tpl: Template, raw: bytes) -> bool:
    """The raw message has the template's lengths and strings at the template's offsets."""
    for offset, value in tpl.lengths:
        if offset + 4 > len(raw) or _U32.unpack_from(raw, offset)[0] != value:
            return False
    return all(raw[offset : offset + len(s)] == s for offset, s in tpl.strings)
