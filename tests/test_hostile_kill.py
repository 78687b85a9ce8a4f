"""After kill -9: a log's stale temporaries are cleaned at its next write, a --jobs worker
does not outlive its run, and two writers of one log folder cannot break it."""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hostile import forked_workers, kill_parent_when, spawned_workers
from test_reports_writers import _report

import reports.registry as registry
from reports import ReportError, write_reports

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_bags" / "town_grid_100.bag"
FORK = multiprocessing.get_context("fork")


def _leftovers(out: Path, bag: str = "town01") -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.name.startswith(f".{bag}."))


def _write_and_hang(out: str) -> None:
    """In a child: start writing town01 with a writer that never returns."""

    def hang(folder: Path, report: object, options: object) -> list[Path]:
        (folder / "started").write_text("")
        time.sleep(3600)
        return []

    registry._WRITERS["hang"] = hang
    write_reports(out, _report(1), ["csv", "hang"])


def _wait_for(predicate: object, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():  # type: ignore[operator]
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def test_a_killed_writers_temporary_is_cleaned_at_the_next_write_a_live_ones_kept(
    tmp_path: Path,
) -> None:
    child = FORK.Process(target=_write_and_hang, args=(str(tmp_path),))
    child.start()
    try:
        _wait_for(lambda: any(tmp_path.glob(".town01.tmp-*/started")))
        (live,) = tmp_path.glob(".town01.tmp-*")
        write_reports(tmp_path, _report(2))  # not blocked by the writer that hangs
        assert live.is_dir(), "the temporary of a live writer was removed"
    finally:
        os.kill(child.pid, signal.SIGKILL)  # type: ignore[arg-type]
        child.join()
    assert live.is_dir()  # kill -9: nothing cleaned it up
    (tmp_path / ".town01.old-0123abcd").mkdir()  # a swap killed between its renames
    write_reports(tmp_path, _report(3))
    assert _leftovers(tmp_path) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["town01"]
    assert len((tmp_path / "town01" / "findings.csv").read_text().splitlines()) == 4


def test_a_folder_a_killed_swap_left_missing_is_restored(tmp_path: Path) -> None:
    write_reports(tmp_path, _report(2))
    # kill -9 between the two renames of a swap: the folder is only at its .old- name
    (tmp_path / "town01").rename(tmp_path / ".town01.old-89abcdef")

    def fails(folder: Path, report: object, options: object) -> list[Path]:
        raise ReportError("disk full")

    registry._WRITERS["fails"] = fails
    try:
        with pytest.raises(ReportError, match="disk full"):
            write_reports(tmp_path, _report(3), ["csv", "fails"])
    finally:
        del registry._WRITERS["fails"]
    assert _leftovers(tmp_path) == []
    assert len((tmp_path / "town01" / "findings.csv").read_text().splitlines()) == 3


def _write_many(out: str, n_findings: int, times: int) -> None:
    for _ in range(times):
        write_reports(out, _report(n_findings))


def test_two_writers_of_one_log_leave_one_whole_folder(tmp_path: Path) -> None:
    write_reports(tmp_path, _report(1))
    final = tmp_path / "town01"
    missing: list[float] = []
    stop = threading.Event()

    def watch() -> None:  # a reader of the folder while it is replaced
        while not stop.is_set():
            if not final.is_dir():
                missing.append(time.monotonic())

    reader = threading.Thread(target=watch)
    reader.start()
    writers = [FORK.Process(target=_write_many, args=(str(tmp_path), n, 12)) for n in (1, 3)]
    for w in writers:
        w.start()
    for w in writers:
        w.join(120)
    stop.set()
    reader.join()
    assert [w.exitcode for w in writers] == [0, 0]
    assert _leftovers(tmp_path) == []
    rows = len((final / "findings.csv").read_text().splitlines()) - 1
    pictures = len(list((final / "img").glob("finding_*.png")))
    assert rows in (1, 3) and pictures == rows  # every file from one writer
    from reports.swap import _exchange

    probe_a, probe_b = tmp_path / "a", tmp_path / "b"
    probe_a.mkdir()
    probe_b.mkdir()
    if _exchange(probe_a, probe_b):  # an atomic swap: a reader never finds the folder gone
        assert missing == []


# --- a --jobs 2 run whose parent is killed -------------------------------------------------


@pytest.fixture
def two_logs(tmp_path: Path) -> Iterator[list[Path]]:
    logs = [tmp_path / "one.bag", tmp_path / "two.bag"]
    for log in logs:
        shutil.copy(SAMPLE, log)
    yield logs


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_no_worker_outlives_a_killed_jobs_run(two_logs: list[Path], tmp_path: Path) -> None:
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        args = [*map(str, two_logs), "--jobs", "2", "--out", str(out)]
        killed = kill_parent_when(args, spawned_workers, settle_s=1.0)  # in their logs
        assert len(killed.started) >= 2, f"attempt {attempt}"  # two workers (and the tracker)
        assert killed.survivors == [], f"attempt {attempt}"
        # the workers unwound their logs: no temporary is left behind either
        assert not list(out.glob(".*.tmp-*"))


# --- a --workers 2 run whose parent is killed while its pool reasons -------------------------


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_no_reasoning_worker_outlives_a_killed_workers_run(tmp_path: Path) -> None:
    # once here (each try audits up to the reasoning); 20 in a row: bench/stress_interrupt.py
    # --kill-parent workers
    config = tmp_path / "small.toml"
    # a window per frame, so that the pool outlasts the kill (with 5 frames a window its 80
    # windows took about 0.1 s, and a kill 0.3 s after both workers were seen came too late);
    # the kill comes as soon as both workers are seen
    config.write_text("frames_per_kb = 1\n")
    args = [str(SAMPLE), "--workers", "2", "--config", str(config), "--out", str(tmp_path / "o")]
    killed = kill_parent_when(args, forked_workers, settle_s=0.0)
    assert len(killed.started) >= 2, "killed before the pool ran"
    assert killed.survivors == []  # the old workers stayed, waiting on their task queue
