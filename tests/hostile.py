"""Running `audit` on hostile input as a user would: a subprocess under a 2 GB address-space
limit and a 60 s timeout, its stderr, exit code, run-summary.json and peak memory.

A case passes when the run ends in time with one line (or a partial audit with its warning),
no traceback, the run summary written and the run's other logs audited.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import struct
import subprocess
import sys
import textwrap
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bagfactory import BagSpec, ObjectSpec, write_bag

ADDRESS_SPACE_BYTES = 2 << 30  # 2 GB: torch, pandas and a small log fit well inside it
TIMEOUT_S = 60.0
ROOT = Path(__file__).resolve().parents[1]

# the CLI, reporting its own peak RSS (and its --jobs workers') on the last stderr line
_RUNNER = textwrap.dedent(
    """
    import resource, sys
    from audit.cli import main
    try:
        code = main(sys.argv[1:])
    finally:
        peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                   resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
        print(f"peak_rss_kb={peak}", file=sys.stderr)
    sys.exit(code)
    """
)


@dataclass(frozen=True)
class Run:
    code: int
    stderr: str
    seconds: float
    peak_rss_mb: float
    out: Path

    @property
    def summary(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.out / "run-summary.json").read_text())
        return data

    def entry(self, log: Path) -> dict[str, Any]:
        entries = [b for b in self.summary["bags"] if b["input"] == str(log)]
        assert len(entries) == 1, self.summary
        return entries[0]

    def error_lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.startswith("audit: error:")]


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE_BYTES, ADDRESS_SPACE_BYTES))


def run_cli(args: list[str], out: Path, *, hook: Path | None = None) -> Run:
    """`audit ARGS --out OUT --quiet` in a subprocess under the limits. `hook`: a folder put on
    PYTHONPATH (a sitecustomize.py there runs in the CLI and in every --jobs worker)."""
    env = dict(os.environ)
    if hook is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(hook), env.get("PYTHONPATH", "")])
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _RUNNER, *args, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        preexec_fn=_limits,
        cwd=ROOT,
        env=env,
        check=False,
    )
    seconds = time.perf_counter() - t0
    peak = [ln for ln in proc.stderr.splitlines() if ln.startswith("peak_rss_kb=")]
    rss = int(peak[-1].split("=")[1]) / 1024 if peak else float("nan")
    return Run(proc.returncode, proc.stderr, seconds, rss, out)


def assert_clean(run: Run) -> None:
    """No traceback on the terminal, the run summary written, within the limits."""
    assert "Traceback" not in run.stderr, run.stderr
    assert (run.out / "run-summary.json").is_file(), run.stderr
    assert run.seconds < TIMEOUT_S


def assert_failed_alone(run: Run, bad: Path, good: Path, error_type: str) -> dict[str, Any]:
    """`bad` failed with one line naming it, `good` was audited, exit 2."""
    assert_clean(run)
    assert run.code == 2, run.stderr
    lines = run.error_lines()
    assert len(lines) == 1 and str(bad) in lines[0], run.stderr
    entry = run.entry(bad)
    assert entry["status"] == "failed" and entry["error_type"] == error_type, entry
    assert run.entry(good)["status"] == "ok"
    assert (run.out / good.name / "report.md").is_file()  # its identity
    return entry


def assert_partial(run: Run, bad: Path, good: Path, warning: str) -> dict[str, Any]:
    """`bad` was audited with a warning containing `warning`; `good` too; no error line."""
    assert_clean(run)
    assert run.code in (0, 1), run.stderr
    assert not run.error_lines(), run.stderr
    entry = run.entry(bad)
    assert entry["status"] == "ok", entry
    assert any(warning in w for w in entry["warnings"]), entry["warnings"]
    assert run.entry(good)["status"] == "ok"
    return entry


OBJECTS = (
    ObjectSpec(1, x0_m=20.0, vx_mps=5.0),
    ObjectSpec(2, x0_m=40.0, y0_m=-3.5, vx_mps=5.0),
)


def good_log(folder: Path, **spec: Any) -> Path:
    """A plain log that every hostile run also audits (it must come out whole)."""
    return write_bag(folder / "good.bag", BagSpec(frames=30, objects=OBJECTS, **spec))


def png_bomb(width: int = 20000, height: int = 20000) -> bytes:
    """A valid grayscale PNG of width x height black pixels: under 0.5 MB on disk, 1.2 GB as a
    decoded BGR picture."""
    comp = zlib.compressobj(9)
    row = b"\x00" * (width + 1)  # the filter byte, then the pixels
    idat = b"".join(comp.compress(row) for _ in range(height)) + comp.flush()

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


# --- processes a run started, read from /proc (Linux) --------------------------------------


def children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its parent's wait is missing


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def spawned_workers(pid: int) -> int:
    """A --jobs run's spawned workers (not its pool's resource tracker)."""
    return sum("spawn_main" in cmdline(c) for c in children(pid) if alive(c))


def forked_workers(pid: int) -> int:
    """A --workers run's forked reasoning workers (its only children)."""
    return sum(alive(c) for c in children(pid))


@dataclass(frozen=True)
class Killed:
    started: list[int]  # the processes the run had started when it was killed
    survivors: list[int]  # those alive 5 s after the kill (then killed)
    gone_after_s: float  # when the last of them had ended, after the kill


def kill_parent_when(
    args: list[str], workers: Callable[[int], int], settle_s: float, wait_s: float = 120.0
) -> Killed:
    """Start `python -m audit ARGS` in its own session; once `workers(pid)` counts two, wait
    `settle_s` more and SIGKILL the run's process alone (kill -9: no handler of it runs), then
    give what it had started (children and theirs) 5 s to end."""
    parent = subprocess.Popen(
        [sys.executable, "-m", "audit", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        cwd=ROOT,
    )
    try:
        deadline = time.monotonic() + wait_s
        while workers(parent.pid) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(settle_s)
        started = [c for c in children(parent.pid) if alive(c)]
        started += [g for c in started for g in children(c)]
    finally:
        parent.kill()
        parent.wait()
    killed = time.monotonic()
    while time.monotonic() < killed + 5.0 and any(alive(p) for p in started):
        time.sleep(0.05)
    gone_after = time.monotonic() - killed
    survivors = [p for p in started if alive(p)]
    for pid in survivors:  # leave nothing behind
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return Killed(started, survivors, gone_after)
