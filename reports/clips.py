"""img/finding_<n>.gif: the seconds around a finding as a small animated GIF (Pillow), each
frame a bird's-eye picture with its caption.

Every frame is mapped to one palette (made from a few of the clip's frames, no dithering): the
pictures have few colours, and quantizing each frame on its own took 15 times as long
(4.1 s against 0.28 s for a 31-frame clip on a busy machine)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from datalog.findings import Finding
from reports.birdseye import render_scene, scene_caption
from reports.errors import ReportError
from reports.model import Scene

CLIP_SIZE_PX = 320
PALETTE_COLOURS = 128


def clip_frames(index: int, finding: Finding, scenes: Sequence[Scene]) -> list[np.ndarray]:
    """The clip's pictures as RGB arrays, one per scene (the caption without its 'shown' line,
    which is the picture's)."""
    out = []
    for scene in scenes:
        caption = [
            line for line in scene_caption(index, finding, scene) if not line.startswith("shown")
        ]
        bgr = render_scene(scene, CLIP_SIZE_PX, caption)
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    # captions wrap to different heights: one height for every frame, the caption band grown
    height = max((f.shape[0] for f in out), default=0)
    return [
        np.vstack([f[: f.shape[0] - CLIP_SIZE_PX], _white(height - f.shape[0]), f[-CLIP_SIZE_PX:]])
        for f in out
    ]


def _white(rows: int) -> np.ndarray:
    return np.full((rows, CLIP_SIZE_PX, 3), 255, dtype=np.uint8)


def clip_bytes(frames: Sequence[np.ndarray], frame_s: float) -> bytes:
    """An animated GIF of `frames` (equal shapes), each shown `frame_s` seconds, looping."""
    if not frames:
        raise ReportError("a clip needs at least one frame")
    pictures = [Image.fromarray(np.ascontiguousarray(f)) for f in frames]
    # the palette from a few frames side by side, so colours that come and go are in it
    sample = np.hstack([np.asarray(f) for f in frames[:: max(1, len(frames) // 6)]])
    palette = Image.fromarray(np.ascontiguousarray(sample)).quantize(
        colors=PALETTE_COLOURS, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
    )
    indexed = [p.quantize(palette=palette, dither=Image.Dither.NONE) for p in pictures]
    buf = io.BytesIO()
    indexed[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=indexed[1:],
        duration=max(20, round(frame_s * 1000)),
        loop=0,
        optimize=False,
    )
    return buf.getvalue()


def write_clip(path: Path, index: int, finding: Finding, scenes: Sequence[Scene]) -> None:
    frames = clip_frames(index, finding, scenes)
    frame_s = (scenes[1].stamp_ns - scenes[0].stamp_ns) / 1e9 if len(scenes) >= 2 else 0.1
    data = clip_bytes(frames, frame_s)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    except OSError as err:
        raise ReportError(f"{path}: cannot write ({err})") from err
