"""Alignment of message streams to the ego odometry clock (vectorised with searchsorted)."""

from __future__ import annotations

import numpy as np


def nearest_within(frame_ns: np.ndarray, msg_ns: np.ndarray, tolerance_ns: int) -> np.ndarray:
    """Per frame, the index of the nearest message within the tolerance, else -1.

    `msg_ns` need not be sorted; ties go to the earlier message.
    """
    out = np.full(len(frame_ns), -1, dtype=np.int64)
    if len(msg_ns) == 0 or len(frame_ns) == 0:
        return out
    order = np.argsort(msg_ns, kind="stable")
    sorted_ns = msg_ns[order]
    right = np.searchsorted(sorted_ns, frame_ns, side="left").clip(0, len(sorted_ns) - 1)
    left = (right - 1).clip(0, None)
    d_left = np.abs(frame_ns - sorted_ns[left])
    d_right = np.abs(sorted_ns[right] - frame_ns)
    best = np.where(d_left <= d_right, left, right)
    dist = np.minimum(d_left, d_right)
    ok = dist <= tolerance_ns
    out[ok] = order[best[ok]]
    return out


def carried_forward(frame_ns: np.ndarray, msg_ns: np.ndarray) -> np.ndarray:
    """Per frame, the index of the last message at or before it (sparse topics), else -1."""
    out = np.full(len(frame_ns), -1, dtype=np.int64)
    if len(msg_ns) == 0:
        return out
    order = np.argsort(msg_ns, kind="stable")
    pos = np.searchsorted(msg_ns[order], frame_ns, side="right") - 1
    ok = pos >= 0
    out[ok] = order[pos[ok]]
    return out


def unmatched(choice: np.ndarray, n_messages: int) -> int:
    """Messages that no frame chose (counted in coverage, never dropped silently)."""
    return int(n_messages - len(np.unique(choice[choice >= 0])))


def expand_rows(
    choice: np.ndarray, starts: np.ndarray, counts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(frame, row) pairs for every row of the message each frame chose."""
    frames = np.flatnonzero(choice >= 0)
    msgs = choice[frames]
    n = counts[msgs]
    total = int(n.sum())
    frame_of_row = np.repeat(frames, n)
    # row index = start of its message + position inside it
    offsets = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(n) - n, n)
    rows = np.repeat(starts[msgs], n) + offsets
    return frame_of_row.astype(np.int64), rows.astype(np.int64)
