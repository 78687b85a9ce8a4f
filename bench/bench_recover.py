"""Memory and time of reading a cut-off log (the recovery path) against the intact log.

    python bench/bench_recover.py [LOG] [--share 0.9]

LOG defaults to a 10-minute, 10 Hz SUMO log at 640x480 (simulated once, cached under
bench/.cache/). The log is cut after `share` of its bytes, as a recorder that lost power
leaves it; then, each in a fresh process, the intact log and the cut one are read with
`read_log` and every camera frame is decoded (what an audit with perception does), and the
wall time and peak RSS of each are printed, and at the end how much of the RSS is heap and how
much the file's pages mapped in (page cache: the kernel drops them under memory pressure). A
recovered log's messages stay in the file, so its heap should be near the intact one's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "bench" / ".cache" / "town_600s_640x480_seed21.mcap"
SIM = ["--scenario", "intersection", "--network", "grid", "--vehicles", "100"]
SIM += ["--duration", "600", "--seed", "21", "--image-size", "640x480"]

CHILD = """
import json, resource, sys, time
from audit.ingest import read_log
from audit.ingest.tables import DEFAULT_TOPICS
t = time.perf_counter()
tables = read_log(sys.argv[1], DEFAULT_TOPICS)
n = 0
for frames, images in tables.camera.iter_batches(256):
    n += len(frames)
status = dict(line.split(":", 1) for line in open("/proc/self/status") if ":" in line)
kb = lambda key: float(status.get(key, "0 kB").split()[0]) / 1024
print(json.dumps({"frames": tables.n_frames, "images": n, "s": time.perf_counter() - t,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "anon_mb": kb("RssAnon"), "file_mb": kb("RssFile"),
                  "cut": any("cut off" in w for w in tables.warnings)}))
"""


def measure(path: Path) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(path)], check=True, capture_output=True, text=True
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, default=DEFAULT)
    ap.add_argument("--share", type=float, default=0.9, help="share of the bytes kept")
    args = ap.parse_args()
    if not args.log.exists():
        if args.log != DEFAULT:
            sys.exit(f"{args.log}: no such log")
        cmd = [sys.executable, "-m", "audit", "simulate", *SIM, "--format", "mcap"]
        subprocess.run([*cmd, "--out", str(DEFAULT), "--quiet"], check=True)
    data = args.log.read_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        cut = Path(tmp) / f"cut{args.log.suffix}"
        cut.write_bytes(data[: int(len(data) * args.share)])
        del data
        print(f"log: {args.log.name}, {args.log.stat().st_size / 1e6:.1f} MB; cut at {args.share}")
        for name, path in (("intact", args.log), ("cut", cut)):
            r = measure(path)
            print(
                f"{name:7s} {r['frames']:6.0f} frames, {r['images']:6.0f} images decoded, "
                f"{r['s']:6.2f} s, peak RSS {r['peak_mb']:6.0f} MB (at the end: heap "
                f"{r['anon_mb']:4.0f} MB, file pages mapped {r['file_mb']:4.0f} MB)"
                + ("  (recovered)" if r["cut"] else "")
            )


if __name__ == "__main__":
    main()
