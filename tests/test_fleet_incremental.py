"""Incremental runs: an unchanged log is skipped, a changed one audited again (issue 14, item 3)."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import pytest

from audit.cli import main
from audit.run.fingerprint import RECORD_FILE

SAMPLES = Path(__file__).resolve().parents[1] / "sample_bags"
LOGS = ("town_grid_100.bag", "clean_grid.mcap")


@pytest.fixture()
def logs(tmp_path: Path) -> Path:
    folder = tmp_path / "logs"
    folder.mkdir()
    for name in LOGS:
        shutil.copy2(SAMPLES / name, folder / name)
    return folder


def _run(logs: Path, out: Path, *extra: str) -> tuple[int, dict[str, object], float]:
    t0 = time.perf_counter()
    code = main([str(logs), "--out", str(out), "--quiet", *extra])
    seconds = time.perf_counter() - t0
    return code, json.loads((out / "run-summary.json").read_text()), seconds


def _statuses(run: dict[str, object]) -> dict[str, str]:
    return {b["bag"]: b["status"] for b in run["bags"]}  # type: ignore[attr-defined, index]


def test_a_second_run_over_unchanged_logs_skips_them_all_in_a_tenth_of_the_time(
    logs: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    code1, first, t1 = _run(logs, out)
    code2, second, t2 = _run(logs, out)
    assert code1 == code2 == 1  # unchanged logs keep their findings, and the exit code
    assert set(_statuses(first).values()) == {"ok"}
    assert set(_statuses(second).values()) == {"skipped"}
    assert second["statistics"]["skipped"] == 2 and second["statistics"]["audited"] == 0  # type: ignore[index]
    assert [b["findings"] for b in first["bags"]] == [b["findings"] for b in second["bags"]]  # type: ignore[attr-defined]
    assert all(b["audited_in_run"] == first["run_id"] for b in second["bags"])  # type: ignore[attr-defined]
    assert t2 < 0.1 * t1, (t1, t2)


def test_touching_one_log_re_audits_exactly_that_log(logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    _run(logs, out)
    target = logs / "clean_grid.mcap"
    st = target.stat()
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    _code, run, _t = _run(logs, out)
    assert _statuses(run) == {"town_grid_100.bag": "skipped", "clean_grid.mcap": "ok"}
    # a byte changed in the middle, size and time kept: only --verify, whole-file hashes, sees it
    _code, run, _t = _run(logs, out, "--verify")  # records them (none were recorded yet)
    assert set(_statuses(run).values()) == {"ok"}
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x01
    st = target.stat()
    target.write_bytes(bytes(data))
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))
    _code, run, _t = _run(logs, out, "--verify")
    assert _statuses(run)["town_grid_100.bag"] == "skipped"
    assert _statuses(run)["clean_grid.mcap"] in ("ok", "failed")  # audited again


def test_force_and_a_changed_config_audit_again(logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    _run(logs, out)
    _code, run, _t = _run(logs, out, "--force")
    assert set(_statuses(run).values()) == {"ok"}
    _code, run, _t = _run(logs, out, "--merge-gap", "0.5")  # another audit fingerprint
    assert set(_statuses(run).values()) == {"ok"}
    # a record that is not one (damaged, or from another tool): audited again
    (out / "clean_grid.mcap" / RECORD_FILE).write_text("{not json")
    _code, run, _t = _run(logs, out, "--merge-gap", "0.5")
    assert _statuses(run) == {"town_grid_100.bag": "skipped", "clean_grid.mcap": "ok"}
