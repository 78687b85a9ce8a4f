"""Image sizes checked before anything is allocated for an image (no cv2 here: ingest reads
sizes while it reads the log, and decodes only later, in batches).

A raw image's size is its declared width and height, a compressed one's comes from its PNG
or JPEG header: a 1 MB PNG can hold a 20000 x 20000 picture, 1.2 GB once decoded. An image
outside the limits of `image_size_error` is refused before it is decoded.
"""

from __future__ import annotations

import struct

MAX_IMAGE_SIDE = 8192  # pixels, either side (an 8K camera is 7680 x 4320)
MAX_IMAGE_PIXELS = 1 << 25  # 33.5 megapixels: about 100 MB as a BGR array
MAX_BATCH_BYTES = 512 << 20  # a decoded batch holds at most this much (fewer, larger images)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic): they carry the size
_JPEG_SOF = frozenset(
    {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
)
_JPEG_NO_LENGTH = frozenset({0x01, *range(0xD0, 0xD9)})  # markers without a length


def image_size_error(width: int, height: int) -> str:
    """Why an image of this size is refused ("" when it is not): no pixels, or more than the
    documented limits (MAX_IMAGE_SIDE per side, MAX_IMAGE_PIXELS in all)."""
    if width <= 0 or height <= 0:
        return f"image of {width}x{height} pixels has no pixels"
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS:
        return (
            f"image of {width}x{height} pixels is over the limit ({MAX_IMAGE_SIDE} pixels a "
            f"side, {MAX_IMAGE_PIXELS} in all)"
        )
    return ""


def header_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header, read without decoding; (0, 0) when the
    payload is neither or its header is cut."""
    if data.startswith(PNG_SIGNATURE):
        # the first chunk is IHDR: length, b"IHDR", width, height (big-endian)
        if len(data) >= 24 and data[12:16] == b"IHDR":
            width, height = struct.unpack(">II", data[16:24])
            return int(width), int(height)
        return 0, 0
    if data[:2] != b"\xff\xd8":
        return 0, 0
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            return 0, 0
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in _JPEG_NO_LENGTH:
            pos += 2
            continue
        (length,) = struct.unpack(">H", data[pos + 2 : pos + 4])
        if marker in _JPEG_SOF:
            if pos + 9 > len(data):
                return 0, 0
            height, width = struct.unpack(">HH", data[pos + 5 : pos + 9])
            return int(width), int(height)
        if length < 2:
            return 0, 0
        pos += 2 + length
    return 0, 0


def batch_size(batch: int, width: int, height: int) -> int:
    """`batch` images at a time, fewer where that many would pass MAX_BATCH_BYTES decoded."""
    per_image = max(1, width * height * 3)
    return max(1, min(batch, MAX_BATCH_BYTES // per_image))
