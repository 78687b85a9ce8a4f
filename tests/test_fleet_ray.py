"""`audit run --executor ray` on a real local Ray (no mocks): the same outputs as the local
executor, a killed worker's log retried, SIGTERM and a bad log handled as locally.

The Ray tests share one Ray (`ray.init(num_cpus=2)`, a module fixture: it takes seconds to
start) and are marked `ray`, outside the default run: `python -m pytest -m ray` (CI runs
them). They skip only where `ray` cannot be imported.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from audit.cli import main

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_bags"
LOGS = sorted(p for p in SAMPLES.iterdir() if p.suffix in (".bag", ".mcap"))

MARK = f"AUDIT_TEST_RAY={os.getpid()}"  # in the environment of the fixture's Ray workers
HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed (the [ray] extra)")


@pytest.fixture(scope="module")
def ray_address() -> Iterator[str]:
    """One local Ray of 2 CPUs for every test here; its address for a CLI in a subprocess."""
    import ray

    from audit.run.ray_executor import AGENT_WAIT_MS

    os.environ.setdefault("RAY_agent_register_timeout_ms", str(AGENT_WAIT_MS))  # a busy machine
    name, value = MARK.split("=")
    os.environ[name] = value  # inherited by this Ray's workers: `_ours`
    for attempt in range(3):  # on a busy machine the raylet may miss Ray's 30 s start-up limit
        try:
            ray.init(
                num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False
            )
            break
        except Exception:
            ray.shutdown()
            if attempt == 2:
                raise
    try:
        yield str(ray.get_runtime_context().gcs_address)
    finally:
        ray.shutdown()


def _bags(out: Path) -> list[dict[str, Any]]:
    run = json.loads((out / "run-summary.json").read_text())
    return [{k: v for k, v in b.items() if k not in ("seconds", "output")} for b in run["bags"]]


_TIMING_KEYS = {"run_time_s", "timings_s", "load_s", "query_s", "wall_s"}
_RUN_KEYS = {"run_id", "written_at", "audited_at"}


def _without_timings(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _without_timings(v) for k, v in data.items() if k not in _TIMING_KEYS}
    if isinstance(data, list):
        return [_without_timings(v) for v in data]
    return data


def _files(folder: Path) -> dict[str, bytes]:
    """Every file of a log's folder, its clock readings taken out."""
    files = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        data = path.read_bytes()
        if path.name == "summary.json":
            data = json.dumps(_without_timings(json.loads(data)), sort_keys=True).encode()
        elif path.name == "fingerprint.json":  # the incremental record names its run
            record = {k: v for k, v in json.loads(data).items() if k not in _RUN_KEYS}
            entry = record.get("entry", {})
            record["entry"] = {k: v for k, v in entry.items() if k not in ("seconds", "output")}
            data = json.dumps(record, sort_keys=True).encode()
        elif path.name == "report.md":
            data = re.sub(rb"^- run time: .*$", b"- run time: <clock>", data, flags=re.M)
        files[str(path.relative_to(folder))] = data
    return files


@pytest.mark.ray
@needs_ray
def test_ray_gives_the_same_outputs_as_local(
    ray_address: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs = [str(p) for p in LOGS]
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert main([*logs, "--out", str(local), "--quiet"]) == 1
    assert main([*logs, "--out", str(on_ray), "--executor", "ray"]) == 1
    err = capsys.readouterr().err
    # live progress: one line per log as it ends, then the run's line
    assert sum("finding(s) in" in line for line in err.splitlines()) == len(logs), err
    assert _bags(local) == _bags(on_ray)  # in the order given
    names = [b["bag"] for b in _bags(local)]
    assert len(names) == len(LOGS) and all(b["status"] == "ok" for b in _bags(on_ray))
    for name in names:
        a, b = _files(local / name), _files(on_ray / name)
        assert a.keys() == b.keys() and "findings.csv" in a, name
        for file in a:
            assert a[file] == b[file], (name, file)


@pytest.mark.ray
@needs_ray
def test_a_bad_log_fails_alone_with_exit_2(
    ray_address: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\nnot really")
    logs = [str(broken), str(SAMPLES / "clean_grid.bag")]
    out = tmp_path / "out"
    assert main([*logs, "--out", str(out), "--executor", "ray", "--quiet"]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(errors) == 1 and errors[0].startswith("audit: error: ") and "broken.bag" in errors[0]
    assert "Traceback" not in errors[0]
    bags = _bags(out)
    assert [b["status"] for b in bags] == ["failed", "ok"]
    assert bags[0]["error_type"] == "IngestError" and bags[1]["findings"] == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "clean_grid.bag",
        "index.md",
        "run-summary.json",
        "store",
    ]


@pytest.mark.ray
@needs_ray
def test_a_log_over_its_time_limit_fails_alone(
    ray_address: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    args = [str(SAMPLES / "mixed_town.bag"), "--out", str(out), "--executor", "ray"]
    assert main([*args, "--log-timeout", "0.2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "time limit of 0.2 s" in err and "Traceback" not in err
    (bag,) = _bags(out)
    assert bag["status"] == "failed" and bag["error_type"] == "TimeLimit"
    # cut midway: no folder, no temp folder left behind
    assert sorted(p.name for p in out.iterdir()) == ["index.md", "run-summary.json", "store"]


def _ours(proc: Path) -> bool:
    """Whether a process belongs to the fixture's Ray, not to another Ray on the machine: its
    workers inherit the environment the fixture started it with."""
    try:
        return MARK.encode() in (proc / "environ").read_bytes().split(b"\0")
    except OSError:
        return False


def _running_tasks() -> list[int]:
    """The pids of this test's Ray workers running a log's audit (their process title)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if cmdline.startswith(b"ray::audit_log") and _ours(entry):
            pids.append(int(entry.name))
    return pids


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.ray
@needs_ray
def test_a_worker_killed_mid_task_is_retried_and_the_run_completes(
    ray_address: str, tmp_path: Path
) -> None:
    logs = [str(SAMPLES / "mixed_town.bag"), str(SAMPLES / "town_grid_100.bag")]
    out = tmp_path / "out"
    codes: list[int] = []
    run = threading.Thread(
        target=lambda: codes.append(main([*logs, "--out", str(out), "--executor", "ray"]))
    )
    run.start()
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and run.is_alive() and time.monotonic() < deadline:
        for pid in _running_tasks():
            os.kill(pid, signal.SIGKILL)  # kill -9 of the worker, mid-task
            killed = pid
            break
        time.sleep(0.05)
    run.join(300)
    assert killed is not None, "no task was seen running"
    assert not Path(f"/proc/{killed}").exists() or killed not in _running_tasks()
    assert codes == [1]
    bags = _bags(out)
    assert [b["status"] for b in bags] == ["ok", "ok"]
    assert [b["findings"] for b in bags] == [2, 2]  # as the sample bags' README lists them
    # what the killed writer may have left (.<log>.tmp-*) went when the log was written again
    assert sorted(p.name for p in out.iterdir()) == [
        "index.md",
        "mixed_town.bag",
        "run-summary.json",
        "store",
        "town_grid_100.bag",
    ]


@pytest.mark.ray
@needs_ray
def test_sigterm_during_a_ray_run_exits_143_with_a_summary_of_what_got_done(
    ray_address: str, tmp_path: Path
) -> None:
    logs = [str(p) for p in LOGS] * 2
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "audit", *logs, "--out", str(out), "--executor", "ray"]
    proc = subprocess.Popen(
        [*cmd, "--ray-address", ray_address],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if "finding(s) in" in line:
            proc.send_signal(signal.SIGTERM)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == 143, "".join(seen) + rest
    assert "Traceback" not in rest and rest.strip().endswith("audit: stopped by SIGTERM")
    run = json.loads((out / "run-summary.json").read_text())
    assert run["exit_code"] == 143 and run["error"] == "stopped by SIGTERM"
    statuses = [b["status"] for b in run["bags"]]
    # a log named twice is audited once (docs/findings.md, a log's identity)
    assert len(statuses) == len(set(logs)) and "not audited" in statuses and "ok" in statuses
    listed = {Path(b["output"]).name for b in run["bags"] if b["status"] == "ok"}
    assert "The run stopped: stopped by SIGTERM." in (out / "index.md").read_text()
    on_disk = {p.name for p in out.iterdir()} - {"run-summary.json", "index.md"}
    assert on_disk == listed
    assert all((out / name / "report.md").is_file() for name in listed)


# --- without Ray: in the default run ---------------------------------------------------------


def test_without_ray_installed_the_ray_executor_is_one_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` meets where it is missing
    log = str(SAMPLES / "clean_grid.bag")
    assert main([log, "--out", str(tmp_path / "out"), "--executor", "ray"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("audit: error: --executor ray:")
    assert "commonsense-audit[ray]" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("options", "said"),
    [
        (["--ray-address", "auto"], "--ray-address: needs --executor ray"),
        (["--log-timeout", "5"], "--log-timeout: needs --executor ray"),
        (["--executor", "ray", "--jobs", "2"], "--jobs 2: --jobs is the local executor's"),
        (["--executor", "ray", "--log-timeout", "0"], "--log-timeout 0: expected a finite"),
        (["--executor", "ray", "--ray-memory-per-log", "inf"], "--ray-memory-per-log inf: "),
        (["--ray-cpus-per-log", "1"], "--ray-cpus-per-log: needs --executor ray"),
    ],
)
def test_executor_options_that_do_not_fit_are_one_line(
    options: list[str], said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = str(SAMPLES / "clean_grid.bag")
    assert main([log, "--out", str(tmp_path / "out"), *options]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and said in err, err


@needs_ray
@pytest.mark.parametrize(
    ("address", "said"),
    [("nowhere", "expected auto or HOST:PORT"), ("127.0.0.1:1", "no Ray cluster answers there")],
)
def test_a_ray_address_that_cannot_be_reached_is_one_line(
    address: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # refused before ray.init, which would retry an unreachable address without end
    log = str(SAMPLES / "clean_grid.bag")
    args = [log, "--out", str(tmp_path / "out"), "--executor", "ray", "--ray-address", address]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and said in err, err
