"""Camera payloads to BGR arrays, decoded lazily in batches (see CameraFrames.iter_batches).

Sizes are checked first (`audit.ingest.image_header`): no array is allocated, and no payload
handed to the decoder, for an image over the limits.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from audit.errors import IngestError
from audit.ingest.image_header import header_size, image_size_error


def decode_images(payloads: Sequence[bytes], encoding: str, width: int, height: int) -> np.ndarray:
    """uint8 BGR images of shape (n, height, width, 3); compressed ones resized to fit."""
    refused = image_size_error(width, height)
    if refused:
        raise IngestError(f"camera images: {refused}")
    out = np.zeros((len(payloads), height, width, 3), dtype=np.uint8)
    for i, data in enumerate(payloads):
        out[i] = _decode_one(data, encoding, width, height, i)
    return out


def _decode_one(data: bytes, encoding: str, width: int, height: int, i: int) -> np.ndarray:
    buf = np.frombuffer(data, dtype=np.uint8)
    if encoding in ("jpeg", "png"):
        refused = image_size_error(*header_size(data))
        if refused:  # a picture the header says is huge is never handed to the decoder
            raise IngestError(f"camera image {i}: {encoding} header: {refused}")
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        if img is None:
            raise IngestError(f"camera image {i}: {encoding} payload cannot be decoded")
        if img.shape[:2] != (height, width):
            img = cv2.resize(img, (width, height))
        return np.asarray(img, dtype=np.uint8)
    channels = {"bgr8": 3, "rgb8": 3, "bgra8": 4}.get(encoding)
    if channels is None:
        raise IngestError(f"camera image {i}: encoding {encoding!r} not supported")
    need = width * height * channels
    if len(buf) < need:
        raise IngestError(
            f"camera image {i}: {len(buf)} bytes, {encoding} {width}x{height} needs {need}"
        )
    # rows may be padded (step > width * channels): take each row's first pixels
    step = len(buf) // height
    img = buf[: step * height].reshape(height, step)[:, : width * channels]
    img = img.reshape(height, width, channels)
    if encoding == "rgb8":
        return img[..., ::-1]
    return img[..., :3]


def image_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a compressed image, (0, 0) when it cannot be decoded. The size comes
    from the header; the picture is decoded only when that size is within the limits."""
    width, height = header_size(data)
    if image_size_error(width, height):
        return width, height
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return 0, 0
    return int(img.shape[1]), int(img.shape[0])
