"""Time `read_log` on a long, busy log: 10 min at 10 Hz, ~100 vehicles, jpeg camera.

    python bench/bench_ingest.py [--minutes 10] [--vehicles 100] [--form ros1] [--keep DIR]

The bag is built with tests/bagfactory.py (writing it takes longer than reading it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from bagfactory import BagSpec, LightSpec, ObjectSpec, straight_path, write_bag  # noqa: E402

from audit.ingest import read_log  # noqa: E402
from audit.ingest.tables import DEFAULT_TOPICS  # noqa: E402


def busy_spec(minutes: float, vehicles: int) -> BagSpec:
    frames = int(minutes * 60 * 10)
    objects = tuple(
        ObjectSpec(track_id=100 + k, x0_m=10.0 * (k % 20), y0_m=3.5 * (k // 20), vx_mps=8.0)
        for k in range(vehicles)
    )
    lights = tuple(LightSpec(light_id=j, x_m=200.0 * j + 50.0, y_m=0.0) for j in range(1, 10))
    claims = [(True, 1, 2)] * frames
    return BagSpec(
        frames=frames,
        ego_path=straight_path(8.0),
        objects=objects,
        lights=lights,
        light_claims={"/labels/traffic_light": claims, "/perception/traffic_light": claims},
        camera="jpeg",
        image_size=(320, 240),
        status={0: {j: 2 for j in range(1, 10)}},
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--form", default="ros1")
    ap.add_argument("--keep", type=Path, default=None, help="write the bag here and keep it")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        where = args.keep or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        target = where / f"bench_{args.form}"
        t0 = time.perf_counter()
        existing = sorted(where.glob(f"bench_{args.form}*"))  # reuse a kept bag
        spec = busy_spec(args.minutes, args.vehicles)
        path = existing[0] if existing else write_bag(target, spec, args.form)
        t1 = time.perf_counter()
        tables = read_log(path, DEFAULT_TOPICS)
        t2 = time.perf_counter()
        size_mb = (
            sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir())) / 1e6
        )
        print(
            f"form={args.form} frames={tables.n_frames} object_rows={len(tables.objects)} "
            f"camera={len(tables.camera) if tables.camera else 0} size={size_mb:.1f}MB"
        )
        print(f"write_s={t1 - t0:.2f} read_log_s={t2 - t1:.2f}")


if __name__ == "__main__":
    main()
