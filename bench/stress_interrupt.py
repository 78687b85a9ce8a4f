"""Ctrl-C during multi-worker reasoning, many times: does every run stop, and how fast?

    python bench/stress_interrupt.py [LOG] [--trials 60] [--max-delay 0.15] [--config FILE]
    python bench/stress_interrupt.py [LOG] --kill-parent {jobs,workers} [--trials 20]

Each trial starts `audit LOG --workers 2` in its own process group (as a shell job), waits
until its progress says "reasoning", sleeps a random 0..max-delay s and sends SIGINT to the
whole group, as a terminal's Ctrl-C does. It counts the exit codes (130: stopped; 1 or 0: the
Ctrl-C was lost and the run went on; -2: ended by the signal itself), runs that do not end
within 30 s (hangs), processes left in the group after the run ended (`ps` tells whether they
are alive or already defunct), and runs that left no run-summary.json. LOG defaults to
sample_bags/town_grid_100.bag with 40 frames per knowledge base (ten windows, so the pool's
start-up falls inside the delays).

With `--kill-parent jobs` each trial starts `audit LOG LOG --jobs 2` (two copies of the log),
waits until both spawned workers run, sleeps a random 0..max-delay s more and SIGKILLs the run's
process alone (kill -9: no handler runs); with `--kill-parent workers`, `audit LOG --workers 2`
with 2 frames per knowledge base, killed once its two forked reasoning workers run. A trial is
clean when no process the run had started (workers, the pool's resource tracker) is alive 5 s
after the kill (issue 13's acceptance: 20 tries); the survivors are counted, then killed.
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
sys.path.insert(0, str(ROOT / "tests"))

from hostile import Killed, forked_workers, kill_parent_when, spawned_workers  # noqa: E402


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


def kill_trial(log: Path, what: str, out: Path, delay: float) -> Killed:
    """One run of `log` (two copies of it with --jobs 2, or --workers 2 over 2 frames a
    knowledge base) SIGKILLed `delay` s after its two workers run."""
    tmp = out.parent / f"{out.name}-copies"
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        if what == "jobs":
            logs = [tmp / f"one{log.suffix}", tmp / f"two{log.suffix}"]
            for copy in logs:
                shutil.copy(log, copy)
            args = [*map(str, logs), "--jobs", "2"]
            workers = spawned_workers
        else:
            config = tmp / "small.toml"
            config.write_text("frames_per_kb = 2\n")
            args = [str(log), "--workers", "2", "--config", str(config)]
            workers = forked_workers
        return kill_parent_when([*args, "--out", str(out)], workers, settle_s=delay)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main_kill(args: argparse.Namespace) -> None:
    rng = random.Random(args.seed)
    clean = 0
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.trials):
            out = Path(tmp) / f"out{i}"
            # the pool of --workers lasts a few seconds: a kill within its first 0.3 s
            longest = 1.0 if args.kill_parent == "jobs" else 0.3
            killed = kill_trial(args.log, args.kill_parent, out, rng.uniform(0, longest))
            n, left, took = len(killed.started), len(killed.survivors), killed.gone_after_s
            clean += n >= 2 and left == 0  # a trial whose pool had ended is not clean
            worst = max(worst, took)
            shutil.rmtree(out, ignore_errors=True)
            print(
                f"{i + 1}/{args.trials}: {n} processes started, {left} alive 5 s after the "
                f"kill; the last ended {took:.2f} s after it",
                flush=True,
            )
    print(
        f"--kill-parent {args.kill_parent}: {clean}/{args.trials} clean (every started "
        f"process gone within 5 s); slowest: {worst:.2f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, default=ROOT / "sample_bags/town_grid_100.bag")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--max-delay", type=float, default=0.15)
    ap.add_argument("--config", type=Path, help="default: frames_per_kb = 40")
    ap.add_argument("--seed", type=int, default=6)
    ap.add_argument("--kill-parent", choices=("jobs", "workers"), help="SIGKILL the run instead")
    args = ap.parse_args()
    if args.kill_parent:
        main_kill(args)
        return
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
