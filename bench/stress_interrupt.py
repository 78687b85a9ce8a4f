"""Ctrl-C during multi-worker reasoning, many times: does every run stop, and how fast?

    python bench/stress_interrupt.py [LOG] [--trials 60] [--max-delay 0.15] [--config FILE]

Each trial starts `audit LOG --workers 2` in its own process group (as a shell job), waits
until its progress says "reasoning", sleeps a random 0..max-delay s and sends SIGINT to the
whole group, as a terminal's Ctrl-C does. It counts the exit codes (130: stopped; 1 or 0: the
Ctrl-C was lost and the run went on; -2: ended by the signal itself), runs that do not end
within 30 s (hangs), processes left in the group after the run ended (`ps` tells whether they
are alive or already defunct), and runs that left no run-summary.json. LOG defaults to
sample_bags/town_grid_100.bag with 40 frames per knowledge base (ten windows, so the pool's
start-up falls inside the delays).
"""

from __future__ import annotations

import argparse
import collections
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


def trial(log: Path, config: Path, out: Path, delay: float) -> tuple[str, float, str, bool]:
    cmd = [sys.executable, "-m", "audit", str(log), "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--config", str(config)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    assert proc.stderr is not None
    for line in proc.stderr:
        if "reasoning" in line:
            break
    time.sleep(delay)
    sent = time.time()
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGINT)
    try:
        code = str(proc.wait(timeout=30))
    except subprocess.TimeoutExpired:
        code = "hang"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    took = time.time() - sent
    left = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True)
    states = ""
    if left.stdout.split():
        ps = ["ps", "-o", "stat=", "-p", ",".join(left.stdout.split())]
        states = subprocess.run(ps, capture_output=True, text=True).stdout.split()[0]
    return code, took, states, (out / "run-summary.json").is_file()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, default=ROOT / "sample_bags/town_grid_100.bag")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--max-delay", type=float, default=0.15)
    ap.add_argument("--config", type=Path, help="default: frames_per_kb = 40")
    ap.add_argument("--seed", type=int, default=6)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    codes: collections.Counter[str] = collections.Counter()
    left: collections.Counter[str] = collections.Counter()
    took: list[float] = []
    no_summary = 0
    with tempfile.TemporaryDirectory() as tmp:
        config = args.config or Path(tmp) / "small.toml"
        if not args.config:
            config.write_text("frames_per_kb = 40\n")
        for i in range(args.trials):
            out = Path(tmp) / f"out{i}"
            code, seconds, states, summary = trial(
                args.log, config, out, rng.uniform(0, args.max_delay)
            )
            codes[code] += 1
            no_summary += not summary
            took.append(seconds)
            if states:
                left[states] += 1
            shutil.rmtree(out, ignore_errors=True)
            print(f"{i + 1}/{args.trials}: exit {code} after {seconds:.2f} s", flush=True)
    print(f"exit codes: {dict(codes)}; left in the group (ps state): {dict(left) or 'none'}")
    print(f"runs that wrote no run-summary.json: {no_summary}")
    median = sorted(took)[len(took) // 2]
    print(f"time from Ctrl-C to exit: median {median:.2f} s, max {max(took):.2f} s")


if __name__ == "__main__":
    main()
