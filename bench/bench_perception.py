"""Frames per second of the traffic-light model at batch 64 on 256x192 BGR camera frames.

    python bench/bench_perception.py [--frames 1024] [--threads 2] [--repeat 3]

"decode excluded": uint8 arrays already in memory, the model's resize included.
"decode included": JPEG bytes (as a CompressedImage carries them) decoded with OpenCV first.
Uses the shipped weights when they load, else a fresh network (speed does not depend on the
weights). The median of the repeats is reported.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import cv2
import numpy as np
import torch

from perception import LightModel, create_model, load_light_model
from perception.errors import ModelError
from perception.synthetic import traffic_light_images

BATCH = 64
WIDTH, HEIGHT = 256, 192


def _model() -> tuple[LightModel, str]:
    try:
        return load_light_model("tl_evidential"), "shipped weights"
    except ModelError as err:
        model = create_model("tl_evidential")
        assert isinstance(model, LightModel)
        return model, f"fresh network ({err})"


def _decode(payloads: list[bytes]) -> np.ndarray:
    out = np.empty((len(payloads), HEIGHT, WIDTH, 3), dtype=np.uint8)
    for i, p in enumerate(payloads):
        img = cv2.imdecode(np.frombuffer(p, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"frame {i}: not a decodable JPEG")
        out[i] = img
    return out


def _time(fn: object, repeat: int) -> float:
    assert callable(fn)
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model, source = _model()
    images, _ = traffic_light_images(args.frames, seed=0, height=HEIGHT, width=WIDTH)
    payloads = [cv2.imencode(".jpg", im)[1].tobytes() for im in images]
    model.predict(images[:BATCH], batch=BATCH)  # warm-up: first calls allocate

    def excluded() -> None:
        model.predict(images, batch=BATCH)

    def included() -> None:
        for start in range(0, len(payloads), BATCH):
            model.predict(_decode(payloads[start : start + BATCH]), batch=BATCH)

    t_ex = _time(excluded, args.repeat)
    t_in = _time(included, args.repeat)
    # two torch threads on an oversubscribed 2-core machine stall at every op: say the load
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"model: tl_evidential, {source}; torch threads {args.threads}; load average {load}")
    print(f"{args.frames} frames {WIDTH}x{HEIGHT}, batch {BATCH}, median of {args.repeat}")
    print(f"decode excluded: {args.frames / t_ex:8.1f} frames/s")
    print(f"decode included: {args.frames / t_in:8.1f} frames/s (JPEG, cv2.imdecode)")


if __name__ == "__main__":
    main()
