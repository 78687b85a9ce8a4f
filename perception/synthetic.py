"""Synthetic traffic-light scenes drawn with OpenCV, for tests, benches and prototyping.

Not a substitute for the simulator's camera: a sky, a road, a few buildings, distractors
(red cars, tail lights) and, in most frames, one signal head with one lit lamp.
"""

from __future__ import annotations

import cv2
import numpy as np

LAMP_COLOURS_BGR = {
    "red": (30, 30, 235),
    "yellow": (30, 200, 240),
    "green": (90, 220, 40),
}


def _scene(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    img = np.empty((height, width, 3), dtype=np.uint8)
    horizon = int(height * rng.uniform(0.4, 0.55))
    sky = np.array(rng.integers(150, 235, 3), dtype=np.float64)
    img[:horizon] = (sky * np.linspace(0.8, 1.0, horizon)[:, None]).astype(np.uint8)[:, None]
    img[horizon:] = rng.integers(70, 110)
    for _ in range(int(rng.integers(2, 6))):
        x0 = int(rng.integers(0, width - 20))
        w = int(rng.integers(20, 70))
        top = int(rng.integers(horizon // 3, horizon))
        colour = tuple(int(c) for c in rng.integers(60, 200, 3))
        cv2.rectangle(img, (x0, top), (x0 + w, horizon), colour, -1)
    for _ in range(int(rng.integers(0, 3))):  # cars, some of them red
        cx = int(rng.integers(10, width - 40))
        cy = int(rng.integers(horizon + 5, height - 15))
        red_car = rng.random() < 0.4
        colour = (40, 40, 200) if red_car else tuple(int(c) for c in rng.integers(30, 220, 3))
        cv2.rectangle(img, (cx, cy), (cx + 30, cy + 14), colour, -1)
        cv2.circle(img, (cx + 3, cy + 4), 2, (20, 20, 250), -1)  # tail lights: small, low
        cv2.circle(img, (cx + 27, cy + 4), 2, (20, 20, 250), -1)
    return img


def _signal_head(img: np.ndarray, rng: np.random.Generator, lit: str) -> None:
    height, width = img.shape[:2]
    r = int(rng.integers(3, 7))
    x = int(rng.integers(2 * r, width - 2 * r))
    y = int(rng.integers(2 * r, int(height * 0.35)))
    cv2.rectangle(img, (x - 2 * r, y - r), (x + 2 * r, y + 7 * r), (25, 25, 25), -1)
    for k, name in enumerate(("red", "yellow", "green")):
        on = name == lit
        colour = LAMP_COLOURS_BGR[name] if on else (55, 55, 55)
        cv2.circle(img, (x, y + 1 + 3 * r * k), r, colour, -1)
        if on:
            cv2.circle(img, (x, y + 1 + 3 * r * k), r // 2, (220, 220, 255), -1)


def traffic_light_images(
    n: int, seed: int = 0, *, height: int = 192, width: int = 256, red_fraction: float = 0.4
) -> tuple[np.ndarray, np.ndarray]:
    """(images uint8 (n, height, width, 3) BGR, labels int64 (n,), 1 = red lamp lit)."""
    rng = np.random.default_rng(seed)
    images = np.empty((n, height, width, 3), dtype=np.uint8)
    labels = np.zeros(n, dtype=np.int64)
    for i in range(n):
        img = _scene(rng, height, width)
        u = rng.random()
        if u < red_fraction:
            _signal_head(img, rng, "red")
            labels[i] = 1
        elif u < 0.9:
            _signal_head(img, rng, str(rng.choice(["yellow", "green"])))
        images[i] = img
    return images, labels


def darken(images: np.ndarray, factor: float = 0.25) -> np.ndarray:
    """A crude 'night': scale all intensities down (an out-of-distribution shift for tests)."""
    return (images.astype(np.float32) * factor).astype(np.uint8)
