"""A SIGTERM in a run's first seconds (its imports, its config, the search for logs) ends it
like a later one: exit 143, one line, and run-summary.json listing every log not audited."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_bags" / "town_grid_100.bag"


def _catches_sigterm(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = next(line for line in status.splitlines() if line.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) >> (signal.SIGTERM - 1) & 1)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("delay_s", [0.0, 0.2])
def test_a_sigterm_in_the_first_seconds_still_writes_the_summary(
    tmp_path: Path, delay_s: float
) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "audit", str(SAMPLE), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 30
    while not _catches_sigterm(proc.pid):  # the first moment it can answer a stop
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.001)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip() == "audit: stopped by SIGTERM", err
    summary = json.loads((out / "run-summary.json").read_text(encoding="utf-8"))
    assert summary["exit_code"] == 143
    assert [b["status"] for b in summary["bags"]] in (["not audited"], ["ok"])
