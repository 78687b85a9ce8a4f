"""One bad log fails alone (issue 13, item 2): hostile logs built here, each audited beside a
good one in a subprocess under a 2 GB address-space limit and a 60 s timeout (tests/hostile.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from bagfactory import BagSpec, write_bag
from hostile import OBJECTS, assert_failed_alone, good_log, run_cli


def test_a_log_whose_every_ego_pose_is_nan_fails_with_one_line(tmp_path: Path) -> None:
    nan_pose = lambda i: (math.nan, math.nan, 0.0, 5.0)  # noqa: E731
    bad = write_bag(
        tmp_path / "nan_ego.bag", BagSpec(frames=30, objects=OBJECTS, ego_path=nan_pose)
    )
    good = good_log(tmp_path)
    run = run_cli([str(bad), str(good)], tmp_path / "out")
    entry = assert_failed_alone(run, bad, good, "IngestError")
    assert "non-finite pose" in entry["error"] and "ego_odometry" in entry["error"]
    assert "traceback" not in entry  # the log's fault, not a bug: nothing for a bug report


# A bug inside one log's audit (here: the signal layer raising for the log named "buggy"),
# injected into the CLI and into every --jobs worker by a sitecustomize on PYTHONPATH
_BUG = """
import audit.signals.tracks as tracks

_build = tracks.build_tracks


def _buggy(tables, cfg, *, vehicles_only):
    if tables.bag == "buggy":
        raise ZeroDivisionError("a bug in the signal layer")
    return _build(tables, cfg, vehicles_only=vehicles_only)


tracks.build_tracks = _buggy
import audit.signals.events as events

events.build_tracks = _buggy
"""


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_unexpected_exception_fails_its_log_alone(tmp_path: Path, jobs: int) -> None:
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_BUG, encoding="utf-8")
    bad = write_bag(tmp_path / "buggy.bag", BagSpec(frames=30, objects=OBJECTS))
    good = good_log(tmp_path)
    after = write_bag(tmp_path / "zlast.bag", BagSpec(frames=30, objects=OBJECTS))
    logs = [str(bad), str(good), str(after)]
    run = run_cli([*logs, "--jobs", str(jobs)], tmp_path / "out", hook=hook)
    entry = assert_failed_alone(run, bad, good, "ZeroDivisionError")
    assert run.entry(after)["status"] == "ok"  # the logs after it are audited too
    (line,) = run.error_lines()
    assert "ZeroDivisionError: a bug in the signal layer" in line
    # the traceback is for the bug report, in the log's folder, never on the terminal
    traceback = Path(entry["traceback"])
    assert traceback == tmp_path / "out" / "buggy" / "traceback.txt"
    text = traceback.read_text(encoding="utf-8")
    assert text.startswith("Traceback") and "_buggy" in text
    assert run.summary["exit_code"] == 2 and run.summary["failed"] == 1
