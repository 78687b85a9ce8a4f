"""Ingest against rosbags' own raw read of the same file, in the same run (issue 17).

    python bench/bench_ingest.py [--duration 600 ...] [--repeat 3] [--vehicles 100] [--seed 21]
    python bench/bench_ingest.py --log PATH            # any log instead of the simulated ones
    python bench/bench_ingest.py --form db3 --minutes 10  # tests/bagfactory.py's busy log

For each log (the SUMO log of bench/bench_audit.py, simulated once and cached under
bench/.cache/; `--duration 60 600 3600` for the 1, 10 and 60-minute logs), each in a fresh
process so that its peak memory is its own:

- rosbags' raw read: every message of the file through rosbags' reader (chunks decompressed,
  nothing deserialised), the median of `--repeat` runs;
- `read_log`, the median of `--repeat` runs, and its ratio to the raw read;
- per topic: messages, MB, and messages and MB per second of rosbags' raw read of that topic
  alone and of ingest's reading and decoding of it (a role's share of `read_log`), with the
  messages that took the slow path (decoded one by one by rosbags);
- the end-to-end stage table of `audit_bag` plus the reports (the pipeline the CLI runs, no
  neural model), the median of `--repeat` runs, with the peak RSS of each stage (sampled
  every 2 ms; the reasoning workers' own peak on the side).

Time figures on a shared machine are noisy: compare the ratios measured in one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]


def busy_log(form: str, minutes: float, vehicles: int) -> Path:
    """tests/bagfactory.py's busy log (every vehicle in every frame, a jpeg camera) of `form`,
    written once under bench/.cache/ (writing it takes longer than reading it)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from bagfactory import BagSpec, LightSpec, ObjectSpec, straight_path, write_bag

    cache = ROOT / "bench" / ".cache"
    cache.mkdir(parents=True, exist_ok=True)
    stem = f"busy_{form}_{minutes:g}min_{vehicles}v"
    existing = sorted(cache.glob(f"{stem}*"))
    if existing:
        return existing[0]
    frames = int(minutes * 60 * 10)
    objects = tuple(
        ObjectSpec(track_id=100 + k, x0_m=10.0 * (k % 20), y0_m=3.5 * (k // 20), vx_mps=8.0)
        for k in range(vehicles)
    )
    claims = [(True, 1, 2)] * frames
    spec = BagSpec(
        frames=frames,
        ego_path=straight_path(8.0),
        objects=objects,
        lights=tuple(LightSpec(light_id=j, x_m=200.0 * j + 50.0, y_m=0.0) for j in range(1, 10)),
        light_claims={"/labels/traffic_light": claims, "/perception/traffic_light": claims},
        camera="jpeg",
        image_size=(320, 240),
        status={0: {j: 2 for j in range(1, 10)}},
    )
    path: Path = write_bag(cache / stem, spec, form)
    return path


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 1e6


class StagePeaks:
    """Peak RSS per stage: a thread samples the RSS; `stage(name)` starts the next stage."""

    def __init__(self) -> None:
        self.current = "start"
        self.peaks: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> StagePeaks:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def stage(self, name: str) -> None:
        self._sample()
        self.current = name
        self._sample()

    def _sample(self) -> None:
        self.peaks[self.current] = max(self.peaks.get(self.current, 0.0), rss_mb())

    def _run(self) -> None:
        while not self._stop.wait(0.002):
            self._sample()


def _reader(path: Path) -> Any:
    """rosbags' own reader of the file (rosbag1's for a .bag: AnyReader would also parse
    every definition, which a raw read does not need)."""
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Reader

        return Reader(path)
    from rosbags.highlevel import AnyReader

    return AnyReader([path])


def raw_read(path: Path) -> tuple[float, dict[str, dict[str, Any]]]:
    """(seconds, per topic: type, messages, bytes) of reading every raw message."""
    topics: dict[str, dict[str, Any]] = {}
    t0, c0 = time.perf_counter(), time.process_time()
    with _reader(path) as reader:
        for conn, _ns, raw in reader.messages():
            entry = topics.setdefault(conn.topic, {"type": conn.msgtype, "msgs": 0, "bytes": 0})
            entry["msgs"] += 1
            entry["bytes"] += len(raw)
    CPU["raw"] = time.process_time() - c0
    return time.perf_counter() - t0, topics


CPU: dict[str, float] = {}  # CPU seconds of the last raw read and read_log (a shared machine)


def raw_read_topic(path: Path, topic: str) -> float:
    t0 = time.perf_counter()
    with _reader(path) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for _ in reader.messages(connections=conns):
            pass
    return time.perf_counter() - t0


def timed_read_log(path: Path) -> tuple[float, dict[str, float], Any]:
    """read_log's seconds, the seconds each role's topic took (read and decoded), the tables."""
    from audit.ingest import read as rd
    from audit.ingest.tables import DEFAULT_TOPICS

    per_role: dict[str, float] = {}
    original: Callable[..., Any] = rd._read_role

    def timed(container: Any, channels: Any, role: Any, topic: str, ticker: Any) -> Any:
        t = time.perf_counter()
        try:
            return original(container, channels, role, topic, ticker)
        finally:
            per_role[topic] = per_role.get(topic, 0.0) + time.perf_counter() - t

    rd._read_role = timed  # type: ignore[assignment]
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        tables = rd.read_log(path, DEFAULT_TOPICS)
        CPU["read_log"] = time.process_time() - c0
        return time.perf_counter() - t0, per_role, tables
    finally:
        rd._read_role = original  # type: ignore[assignment]


def end_to_end(path: Path, workers: int, peaks: StagePeaks) -> tuple[float, dict[str, float]]:
    from audit.config import AuditConfig
    from audit.run.pipeline import audit_bag, write_options
    from reports import write_reports

    cfg = dataclasses.replace(AuditConfig(), workers=workers)
    t0 = time.perf_counter()
    result = audit_bag(path, cfg, progress=peaks.stage)
    peaks.stage("reports")
    with tempfile.TemporaryDirectory() as out:
        write_reports(Path(out), result.report, options=write_options(cfg))
    total = time.perf_counter() - t0
    laps = dict(result.timings_s)
    laps["reports"] = total - sum(laps.values())  # and anything between the stages
    peaks.stage("done")
    return total, laps


def one_log(path: Path, repeat: int, workers: int) -> dict[str, Any]:
    """Every measurement of one log (run in its own process)."""
    raw_s, topics = [], {}
    ingest_s, role_s, raw_cpu, ingest_cpu = [], [], [], []
    for _ in range(repeat):  # alternate so that load changes hit both alike
        s, topics = raw_read(path)
        raw_s.append(s)
        raw_cpu.append(CPU["raw"])
        s, per_role, tables = timed_read_log(path)
        ingest_s.append(s)
        ingest_cpu.append(CPU["read_log"])
        role_s.append(per_role)
        print(  # as it goes, on stderr: a run cut short still says what it measured
            f"{path.name}: raw read {raw_s[-1]:.2f} s ({raw_cpu[-1]:.2f} s CPU), read_log "
            f"{s:.2f} s ({ingest_cpu[-1]:.2f} s CPU)",
            file=sys.stderr,
            flush=True,
        )
    topic_raw = {
        t: statistics.median(raw_read_topic(path, t) for _ in range(repeat)) for t in topics
    }
    slow = {c.topic: c.slow_path for c in tables.coverage.values() if c.present}
    totals, laps_runs = [], []
    with StagePeaks() as peaks:
        for _ in range(repeat):
            total, laps = end_to_end(path, workers, peaks)
            totals.append(total)
            laps_runs.append(laps)
            print(f"{path.name}: end to end {total:.2f} s {laps}", file=sys.stderr, flush=True)
    stages = {k: statistics.median(run[k] for run in laps_runs) for k in laps_runs[0]}
    return {
        "log": str(path),
        "size_mb": path.stat().st_size / 1e6,
        "frames": tables.n_frames,
        "raw_read_s": statistics.median(raw_s),
        "read_log_s": statistics.median(ingest_s),
        "raw_runs_s": raw_s,
        "raw_cpu_s": statistics.median(raw_cpu),
        "read_log_cpu_s": statistics.median(ingest_cpu),
        "read_log_runs_s": ingest_s,
        "topics": {
            t: {
                **v,
                "raw_s": topic_raw[t],
                "ingest_s": statistics.median(r.get(t, float("nan")) for r in role_s),
                "slow_path": slow.get(t, 0),
            }
            for t, v in topics.items()
        },
        "end_to_end_s": statistics.median(totals),
        "end_to_end_runs_s": totals,
        "stages_s": stages,
        "stage_peak_rss_mb": {k: v for k, v in peaks.peaks.items() if k not in ("start", "done")},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "workers_peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
    }


def show(r: dict[str, Any]) -> None:
    print(f"\n## {Path(r['log']).name}: {r['size_mb']:.1f} MB, {r['frames']} frames")
    ratio = r["read_log_s"] / r["raw_read_s"]
    print(
        f"rosbags raw read {r['raw_read_s']:.2f} s, read_log {r['read_log_s']:.2f} s "
        f"= {ratio:.2f}x the raw read (medians; runs: raw "
        f"{', '.join(f'{s:.2f}' for s in r['raw_runs_s'])}; read_log "
        f"{', '.join(f'{s:.2f}' for s in r['read_log_runs_s'])})"
    )
    print(
        f"CPU time: raw read {r['raw_cpu_s']:.2f} s, read_log {r['read_log_cpu_s']:.2f} s "
        f"= {r['read_log_cpu_s'] / r['raw_cpu_s']:.2f}x"
    )
    print(
        "\n| topic | type | msgs | MB | raw msgs/s | raw MB/s | ingest msgs/s | ingest MB/s "
        "| slow path |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for topic, t in sorted(r["topics"].items(), key=lambda kv: -kv[1]["msgs"]):
        mb = t["bytes"] / 1e6
        ing = t["ingest_s"]
        print(
            f"| {topic} | {t['type'].split('/')[-1]} | {t['msgs']} | {mb:.1f} "
            f"| {t['msgs'] / t['raw_s']:,.0f} | {mb / t['raw_s']:.1f} "
            f"| {t['msgs'] / ing:,.0f} | {mb / ing:.1f} | {t['slow_path']} |"
            if ing == ing and ing > 0
            else f"| {topic} | {t['type'].split('/')[-1]} | {t['msgs']} | {mb:.1f} "
            f"| {t['msgs'] / t['raw_s']:,.0f} | {mb / t['raw_s']:.1f} | (not read) | | |"
        )
    print(
        f"\nend to end {r['end_to_end_s']:.2f} s (median; runs "
        f"{', '.join(f'{s:.2f}' for s in r['end_to_end_runs_s'])})\n"
    )
    print("| stage | s | peak RSS MB |")
    print("|---|---:|---:|")
    names = {"events and clusters": "clustering"}
    peaks = {names.get(k, k): v for k, v in r["stage_peak_rss_mb"].items()}
    for stage, s in r["stages_s"].items():
        print(f"| {stage} | {s:.2f} | {peaks.get(stage, float('nan')):.0f} |")
    print(
        f"\npeak RSS {r['peak_rss_mb']:.0f} MB "
        f"(reasoning workers {r['workers_peak_rss_mb']:.0f} MB)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, nargs="+", default=[600.0])
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--log", type=Path, nargs="+", default=None, help="these logs instead")
    ap.add_argument("--form", default=None, help="bagfactory's busy log: ros1, mcap or db3")
    ap.add_argument("--minutes", type=float, default=10.0, help="of the busy log")
    ap.add_argument("--one", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    if args.one is not None:  # the child: one log, results as JSON on stdout
        print(json.dumps(one_log(args.one, args.repeat, args.workers)))
        return
    if args.log:
        logs = list(args.log)
    elif args.form:
        logs = [busy_log(args.form, args.minutes, args.vehicles)]
    else:
        from bench_audit import ensure_log

        logs = [ensure_log(d, args.vehicles, args.seed)[0] for d in args.duration]
    results = []
    for log in logs:
        out = subprocess.run(
            [sys.executable, __file__, "--one", str(log), "--repeat", str(args.repeat),
             "--workers", str(args.workers)],
            check=True, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        results.append(json.loads(out.stdout.strip().splitlines()[-1]))
        show(results[-1])
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
