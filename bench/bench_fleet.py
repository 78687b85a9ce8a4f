"""Fleet benchmark: 100 one-minute logs audited serially, with `--jobs 2` and on Ray, in one run.

    python bench/bench_fleet.py [--logs 100] [--distinct 20] [--cores 64]

The logs are simulated once with `audit simulate` (one-minute grid-town drives, 100 vehicles,
seeds 1000 + i) and cached under bench/.cache/fleet/ (gitignored). `--distinct N` simulates N
of them and fills the rest with byte copies (each copy is a log of its own to the auditor; a
SUMO run costs about as much CPU as auditing the log, so 100 distinct drives would take longer
to make than to audit); `--distinct 100` makes every one.

Each executor audits the logs in a fresh `audit` process, twice: all logs, then one log alone.
The single-log run gives the executor's fixed cost (imports, Ray's start-up; `--jobs` runs a
single log in-process, so its single-log run is serial's);
the difference between the two, over the logs it adds, its marginal wall time per log. From
these, per executor:

- logs per minute (all logs, wall clock, start-up included);
- per-log overhead: marginal wall time per log x the logs it runs at once, less the audit's own
  time per log (the `seconds` of each log in run-summary.json, measured inside the worker);
- peak memory: the largest resident set of any worker process (the `audit` process itself for
  serial; the spawn workers for --jobs; the `ray::` worker processes for Ray) and of the
  driver, sampled from /proc every 0.1 s;
- a projection to `--cores` cores: cores / (audit time + overhead per log) logs per second,
  plus the fixed cost once (storage bandwidth and the driver's own work assumed not to bind).

The figures go to stdout and to bench/.cache/fleet-results.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "bench" / ".cache" / "fleet"
RESULTS = ROOT / "bench" / ".cache" / "fleet-results.json"
SEED0 = 1000
PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024


def ensure_logs(n: int, distinct: int) -> list[Path]:
    """`n` one-minute logs in the cache: the first `distinct` simulated, the rest copies."""
    CACHE.mkdir(parents=True, exist_ok=True)
    logs = [CACHE / f"drive_{i:03d}.bag" for i in range(n)]
    for i, path in enumerate(logs):
        if path.exists():
            continue
        if i < distinct:
            t0 = time.perf_counter()
            cmd = ["audit", "simulate", "--scenario", "intersection", "--duration", "60"]
            cmd += ["--seed", str(SEED0 + i), "--out", str(path)]
            subprocess.run(cmd, check=True, capture_output=True)
            print(f"simulated {path.name} in {time.perf_counter() - t0:.1f} s", flush=True)
        else:
            tmp = path.with_suffix(".bag.tmp")
            shutil.copyfile(logs[i % distinct], tmp)
            tmp.rename(path)
    return logs


# --- memory of a process tree, from /proc ----------------------------------------------------


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, resident set in kB), or None for a process gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return int(fields[1]), int(fields[21]) * PAGE_KB


def _cmdline(pid: int) -> str:
    try:
        return (
            Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        )
    except OSError:
        return ""


def _kind(cmdline: str) -> str:
    if cmdline.startswith("ray::"):
        task = cmdline.split()[0]
        return "worker" if task in ("ray::audit_log", "ray::IDLE") else "ray-service"
    if "multiprocessing" in cmdline and "spawn" in cmdline:
        return "worker"
    return "other"


@dataclass
class TreeMemory:
    """The largest resident set seen per process of a tree, by what the process is."""

    root: int
    peak_kb: dict[int, int] = field(default_factory=dict)
    kind: dict[int, str] = field(default_factory=dict)

    def sample(self) -> None:
        parents = {}
        for entry in os.listdir("/proc"):
            if entry.isdigit() and (st := _stat(int(entry))) is not None:
                parents[int(entry)] = st
        tree, frontier = {self.root}, [self.root]
        children: dict[int, list[int]] = {}
        for pid, (ppid, _) in parents.items():
            children.setdefault(ppid, []).append(pid)
        while frontier:
            for child in children.get(frontier.pop(), []):
                if child not in tree:
                    tree.add(child)
                    frontier.append(child)
        for pid in tree:
            if pid not in parents:
                continue
            rss = parents[pid][1]
            self.peak_kb[pid] = max(self.peak_kb.get(pid, 0), rss)
            if pid == self.root:
                self.kind[pid] = "driver"
            elif self.kind.get(pid) != "worker":  # a Ray worker is ray::IDLE between tasks
                self.kind[pid] = _kind(_cmdline(pid))

    def peak_mb(self, kind: str) -> float:
        peaks = [kb for pid, kb in self.peak_kb.items() if self.kind.get(pid) == kind]
        return round(max(peaks, default=0) / 1024, 1)


# --- one executor ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    executor: str
    logs: int
    wall_s: float
    audit_s: list[float]  # each log's own audit time (run-summary.json `seconds`)
    driver_peak_mb: float
    worker_peak_mb: float
    exit_code: int


EXECUTORS = {
    "serial": ([], 1),
    "jobs2": (["--jobs", "2"], 2),
}


def run_executor(name: str, options: list[str], logs: list[Path]) -> Run:
    out = Path(tempfile.mkdtemp(prefix=f"fleet-{name}-"))
    cmd = [sys.executable, "-m", "audit", *map(str, logs), "--out", str(out), "--quiet", *options]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    memory = TreeMemory(proc.pid)
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            memory.sample()
            time.sleep(0.1)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    _, err = proc.communicate()
    wall = time.perf_counter() - t0
    done.set()
    watcher.join()
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{name}: audit exited {proc.returncode}: {err.strip()[-500:]}")
    summary = json.loads((out / "run-summary.json").read_text())
    shutil.rmtree(out, ignore_errors=True)
    serial_worker = memory.peak_mb("driver") if name == "serial" else memory.peak_mb("worker")
    return Run(
        executor=name,
        logs=len(logs),
        wall_s=round(wall, 2),
        audit_s=[b["seconds"] for b in summary["bags"]],
        driver_peak_mb=memory.peak_mb("driver"),
        worker_peak_mb=serial_worker,
        exit_code=proc.returncode,
    )


def figures(full: Run, single: Run, parallel: int, cores: int) -> dict[str, float]:
    mean_audit = statistics.fmean(full.audit_s)
    fixed = single.wall_s - single.audit_s[0]
    marginal = (full.wall_s - single.wall_s) / max(1, full.logs - 1)
    overhead = marginal * parallel - mean_audit
    per_log = mean_audit + max(0.0, overhead)
    return {
        "logs_per_min": round(full.logs / full.wall_s * 60, 1),
        "wall_s": full.wall_s,
        "fixed_s": round(fixed, 2),
        "marginal_wall_s_per_log": round(marginal, 3),
        "audit_s_per_log": round(mean_audit, 3),
        "overhead_s_per_log": round(overhead, 3),
        "driver_peak_mb": full.driver_peak_mb,
        "worker_peak_mb": full.worker_peak_mb,
        f"projected_logs_per_min_{cores}_cores": round(cores / per_log * 60, 0),
        f"projected_min_for_10000_logs_{cores}_cores": round(
            (fixed + 10000 * per_log / cores) / 60, 1
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", type=int, default=100)
    parser.add_argument("--distinct", type=int, default=20)
    parser.add_argument("--cores", type=int, default=64, help="the cluster to project to")
    parser.add_argument(
        "--executors", default="serial,jobs2,ray", help="which to run, comma-separated"
    )
    args = parser.parse_args()
    logs = ensure_logs(args.logs, min(args.distinct, args.logs))
    executors = dict(EXECUTORS)
    # the Ray the CLI starts for the run takes every core of this machine (2 here)
    executors["ray"] = (["--executor", "ray"], os.cpu_count() or 1)
    results: dict[str, dict[str, float]] = {}
    runs = {}
    print(
        f"{len(logs)} logs ({min(args.distinct, args.logs)} distinct), {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f} at the start",
        flush=True,
    )
    for name in args.executors.split(","):
        options, parallel = executors[name]
        full = run_executor(name, options, logs)
        single = run_executor(name, options, logs[:1])
        runs[name] = [asdict(full), asdict(single)]
        results[name] = figures(full, single, parallel, args.cores)
        print(name, json.dumps(results[name]), flush=True)
    results["machine"] = {
        "cores": float(os.cpu_count() or 0),
        "load_average_1min_at_end": round(os.getloadavg()[0], 1),
    }
    RESULTS.write_text(json.dumps({"figures": results, "runs": runs}, indent=2) + "\n")
    print(f"-> {RESULTS}")


if __name__ == "__main__":
    main()
