"""SIGKILL `audit run` at random moments and check the findings store after each kill
(issue 14, item 4's acceptance): every run folder's three tables read, every findings row
has its run, nothing but whole run folders in the store, and each kill adds one run or none.

    python bench/kill_store.py [--tries 20] [--seed 14] [--work DIR]

Even tries kill at a time drawn uniformly over 0..1.1 times the last run that ended by
itself; odd tries kill 0 to 30 ms after the run's store temporary (`.store.tmp-*`) appears,
inside the writing of the store. Prints one line per try and a total; exits 1 if any check
failed.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def check(out: Path) -> tuple[int, list[str]]:
    """(runs in the store, problems found)."""
    import pyarrow.parquet as pq

    import audit.findings
    from audit.store import TABLES, run_ids, store_dir

    problems = []
    ids = run_ids(out)
    folder = store_dir(out)
    if folder.is_dir():
        extra = sorted(set(os.listdir(folder)) - {f"run={r}" for r in ids})
        if extra:
            problems.append(f"not whole runs in the store: {extra}")
    for run_id in ids:
        tables = {t: pq.read_table(folder / f"run={run_id}" / f"{t}.parquet") for t in TABLES}
        runs = set(tables["run"].column("run_id").to_pylist())
        if runs != {run_id}:
            problems.append(f"run={run_id}: run.parquet holds {runs}")
        for t in ("logs", "findings"):
            orphans = set(tables[t].column("run_id").to_pylist()) - runs
            if orphans:
                problems.append(f"run={run_id}: {t} rows without their run: {orphans}")
    if ids:
        table = audit.findings.load(out, run="all")
        if not set(table["run_id"]) <= set(ids):
            problems.append("load(run='all') has rows of runs not in the store")
    return len(ids), problems


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tries", type=int, default=20)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--work", type=Path)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="kill-store-"))
    logs, out = work / "logs", work / "out"
    logs.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / "sample_bags" / "clean_grid.mcap", logs / "clean_grid.mcap")
    from fleet_logs import SECOND_ERROR, fix_labels

    fix_labels(logs / "drive.bag", SECOND_ERROR)
    cmd = [sys.executable, "-m", "audit", str(logs), "--out", str(out), "--quiet", "--force"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=False, capture_output=True)
    full_s = time.perf_counter() - t0
    print(f"a full run: {full_s:.1f} s (shared machine)")
    rng = random.Random(args.seed)
    failed = 0
    committed = 0
    for i in range(args.tries):
        before, _ = check(out)
        proc = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        started = time.perf_counter()
        if i % 2:
            at = rng.uniform(0.0, 0.03)
            when = f"{at * 1000:4.1f} ms after the store temporary appeared"
            while proc.poll() is None and not any(out.glob(".store.tmp-*")):
                time.sleep(0.002)
            time.sleep(at)
        else:
            at = rng.uniform(0.0, 1.1) * full_s
            when = f"at {at:5.1f} s"
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=at)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            how = "killed"
        else:
            how = f"ended by itself ({proc.returncode})"
            full_s = time.perf_counter() - started
        after, problems = check(out)
        if after not in (before, before + 1):
            problems.append(f"runs went from {before} to {after}")
        committed += after - before
        failed += bool(problems)
        print(
            f"try {i + 1:2d}: kill {when}, {how}; runs {before} -> {after}; "
            + ("OK" if not problems else "PROBLEMS: " + "; ".join(problems)),
            flush=True,
        )
    print(f"{args.tries} tries, {committed} runs committed, {failed} with problems")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
