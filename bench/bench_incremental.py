"""Incremental runs on the sample bags (issue 14, item 3's acceptance): a first run, a second
over the unchanged logs, then a third after one log's modification time moved.

    python bench/bench_incremental.py [--work DIR]

For each run: the wall time of the whole `audit` process, the time inside the run (its
run-summary.json start_time to end_time) and the logs audited / skipped. All in one go, so
the ratios are of one machine state.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(logs: Path, out: Path) -> tuple[float, float, dict[str, int]]:
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "audit", str(logs), "--out", str(out), "--quiet"]
    subprocess.run(cmd, check=False, capture_output=True)
    wall = time.perf_counter() - t0
    summary = json.loads((out / "run-summary.json").read_text())
    start, end = (
        datetime.fromisoformat(summary[k].replace("Z", "+00:00"))
        for k in ("start_time", "end_time")
    )
    stats = summary["statistics"]
    return wall, (end - start).total_seconds(), {k: stats[k] for k in ("audited", "skipped")}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-incremental-"))
    logs, out = work / "logs", work / "out"
    logs.mkdir(parents=True, exist_ok=True)
    for p in sorted((ROOT / "sample_bags").iterdir()):
        if p.suffix in (".bag", ".mcap"):
            shutil.copy2(p, logs / p.name)
    first = _run(logs, out)
    second = _run(logs, out)
    touched = sorted(logs.iterdir())[0]
    st = touched.stat()
    os.utime(touched, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    third = _run(logs, out)
    for name, (wall, inside, counts) in (
        ("first", first),
        ("second (unchanged)", second),
        (f"third ({touched.name} touched)", third),
    ):
        print(f"{name:32s} process {wall:6.2f} s, inside the run {inside:6.2f} s, {counts}")
    print(
        f"second / first: process {second[0] / first[0]:.3f}, inside the run "
        f"{second[1] / first[1]:.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
