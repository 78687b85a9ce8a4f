"""The command line as users and nightly jobs see it: exit codes, one-line errors, outputs."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from testdata import REALBAGS

from audit.cli import COMMANDS, build_parser, main
from audit.run.identity import log_identity

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_bags"

# realbag -> the Odometry topic that a user would remap as the ego (the rest have none)
ODOMETRY = {
    "cra-ros-pkg+robot_localization/test/test1.bag": "/husky_velocity_controller/odom",
    "cra-ros-pkg+robot_localization/test/test2.bag": "/jackal_velocity_controller/odom",
    "embarktrucks+embag/test/test.bag": "/base_pose_ground_truth",
}


def _realbags() -> list[Path]:
    return sorted(
        p for p in REALBAGS.rglob("*") if p.suffix in (".bag", ".mcap", ".db3") and p.is_file()
    ) + sorted(p.parent for p in REALBAGS.rglob("metadata.yaml"))


def _one_error_line(err: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.startswith("audit: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "path", _realbags(), ids=lambda p: str(p.relative_to(REALBAGS)) if REALBAGS in p.parents else p
)
def test_every_real_bag_audits_or_fails_with_one_line(
    path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rel = path.relative_to(REALBAGS).as_posix()
    args = [str(path), "--out", str(tmp_path), "--quiet"]
    if rel in ODOMETRY:
        args += ["--topic", f"ego_odometry={ODOMETRY[rel]}"]
    code = main(args)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if rel in ODOMETRY:
        assert code == 0, captured.err
        summary = json.loads((tmp_path / log_identity(path) / "summary.json").read_text())
        missing = [r for r, c in summary["coverage"].items() if not c["usable"]]
        assert "objects" in missing  # and the report says which evidence was missing
        report = (tmp_path / log_identity(path) / "report.md").read_text()
        assert "Missing evidence" in report
        # no claim stream: its zero findings are said to mean nothing, once, not per topic
        assert "nothing to audit" in report and "No rule fired" not in report
        run = json.loads((tmp_path / "run-summary.json").read_text())
        entry = run["bags"][0]
        assert entry["claim_sources"] == []
        assert [w for w in entry["warnings"] if "no claim stream to audit" in w]
        assert not [w for w in entry["warnings"] if "perception_traffic_light" in w]
    else:
        assert code == 2
        _one_error_line(captured.err)
        assert str(path) in captured.err
        run = json.loads((tmp_path / "run-summary.json").read_text())
        assert run["exit_code"] == 2 and run["bags"][0]["status"] == "failed"


def test_missing_ego_names_role_topic_and_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = REALBAGS / "cra-ros-pkg+robot_localization/test/test2.bag"
    assert main([str(bag), "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "ego_odometry" in err and "/carla/ego_vehicle/odometry" in err
    assert "--topic ego_odometry=" in err


def test_exit_codes_and_run_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clean, dirty = SAMPLES / "clean_grid.bag", SAMPLES / "town_grid_100.bag"
    assert main([str(clean), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert main([str(dirty), "--out", str(tmp_path / "b"), "--quiet"]) == 1
    run = json.loads((tmp_path / "b" / "run-summary.json").read_text())
    assert run["exit_code"] == 1 and run["bags"][0]["findings"] >= 1
    assert "/labels/traffic_light" in run["bags"][0]["claim_sources"]
    assert not [w for w in run["bags"][0]["warnings"] if "no claim stream" in w]
    for name in ("findings.csv", "frames.csv", "report.md", "summary.json"):
        assert (tmp_path / "b" / "town_grid_100.bag" / name).is_file()
    # one unreadable log among good ones: the good one is still audited, the run exits 2
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\nnot really")
    code = main([str(broken), str(clean), "--out", str(tmp_path / "c"), "--quiet"])
    assert code == 2
    run = json.loads((tmp_path / "c" / "run-summary.json").read_text())
    assert [b["status"] for b in run["bags"]] == ["failed", "ok"]
    assert (tmp_path / "c" / "clean_grid.bag" / "report.md").is_file()
    # the same on one page for people: every log a row, each audited one linked to its report
    index = (tmp_path / "c" / "index.md").read_text()
    assert "2 logs: 1 audited" in index and "Exit code 2" in index
    assert f"| {broken} | failed: " in index
    links = re.findall(r"\[report\.md\]\(<([^>]+)>\)", index)
    assert links == ["clean_grid.bag/report.md"] and (tmp_path / "c" / links[0]).is_file()
    _one_error_line(capsys.readouterr().err)


def test_each_log_is_reported_as_it_ends(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\nnot really")
    clean = SAMPLES / "clean_grid.bag"
    assert main([str(broken), str(clean), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.splitlines()
    error = next(i for i, line in enumerate(lines) if line.startswith("audit: error: "))
    second = next(i for i, line in enumerate(lines) if line.startswith("[2/2] clean_grid.bag"))
    assert error < second  # not held back until the whole run is over
    assert f"{clean}: 0 finding(s) in " in lines[-2]
    assert lines[-1] == (
        f"2 logs: 1 audited (0 with findings), 1 failed -> {tmp_path / 'o' / 'run-summary.json'}"
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--rules", "no_such_pack"], "no_such_pack"),
        (["--topic", "front=/x"], "unknown role 'front'"),
        (["--invoke", "uncertainty"], "--perception"),
        (["--threshold", "high", "--perception"], "--threshold"),
    ],
)
def test_bad_options_give_one_line_and_exit_2(
    args: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main([str(SAMPLES / "clean_grid.bag"), "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert code == 2
    _one_error_line(err)
    assert needle in err
    assert not (tmp_path / "clean_grid.bag").exists()


def test_bad_config_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[clusters]\nepsilon = 3\n")
    code = main([str(SAMPLES / "clean_grid.bag"), "--config", str(cfg), "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    _one_error_line(err)
    assert "epsilon" in err and str(cfg) in err


def test_missing_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "nope.bag"), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    _one_error_line(capsys.readouterr().err)


def test_existing_output_is_replaced_whole(tmp_path: Path) -> None:
    bag = tmp_path / "town_grid_100.bag"
    shutil.copy(SAMPLES / "town_grid_100.bag", bag)
    out = tmp_path / "out"
    (out / "town_grid_100.bag").mkdir(parents=True)
    (out / "town_grid_100.bag" / "stale.txt").write_text("old")
    assert main([str(bag), "--out", str(out), "--quiet"]) == 1
    assert not (out / "town_grid_100.bag" / "stale.txt").exists()


def test_every_command_has_help() -> None:
    parser = build_parser()
    text = parser.format_help()
    for name, (help_text, _, _) in COMMANDS.items():
        assert name in text
        assert help_text.strip()


def test_each_command_usage_names_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    for name in COMMANDS:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        first = capsys.readouterr().out.splitlines()[0]
        assert first.startswith(f"usage: audit {name} "), first


def test_list_rules_and_explain(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list-rules"]) == 0
    out = capsys.readouterr().out
    assert "traffic_light.green_contradicted" in out and "obstacle." in out
    rule = next(w for w in out.split() if w.startswith("obstacle."))
    assert main(["explain", rule]) == 0
    assert rule in capsys.readouterr().out
    assert main(["explain", "traffic_light.nope"]) == 2
    _one_error_line(capsys.readouterr().err)


def test_python_dash_m_works() -> None:
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "audit", "--help"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0 and "simulate" in proc.stdout


def test_an_audit_without_perception_never_loads_torch(tmp_path: Path) -> None:
    """torch costs about 2 s to import: the CLI and a plain audit must not pay it."""
    import subprocess
    import sys

    code = (
        "import sys; from audit.cli import main; "
        f"rc = main([{str(SAMPLES / 'clean_grid.bag')!r}, '--out', {str(tmp_path)!r}, '--quiet']); "
        "print(rc, 'torch' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["0", "False"]


def test_a_run_stopped_midway_still_lists_what_was_done(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import audit.run.pipeline
    from audit.errors import ConfigError

    real = audit.run.pipeline.audit_bag
    calls: list[Path] = []

    def second_fails(path: Path, *args: object, **kwargs: object) -> object:
        calls.append(path)
        if len(calls) == 2:
            raise ConfigError("model x: weights not found")
        return real(path, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(audit.run.pipeline, "audit_bag", second_fails)
    logs = [SAMPLES / "clean_grid.bag", SAMPLES / "town_grid_100.bag", SAMPLES / "clean_grid.mcap"]
    assert main([*map(str, logs), "--out", str(tmp_path), "--quiet"]) == 2
    _one_error_line(capsys.readouterr().err)
    run = json.loads((tmp_path / "run-summary.json").read_text())
    assert run["exit_code"] == 2 and "weights not found" in run["error"]
    assert [b["status"] for b in run["bags"]] == ["ok", "not audited", "not audited"]
    assert run["failed"] == 2 and run["bags"][0]["findings"] == 0


def test_jobs_audit_logs_in_parallel_with_the_same_results(tmp_path: Path) -> None:
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\nnot really")
    logs = [str(SAMPLES / "town_grid_100.bag"), str(broken), str(SAMPLES / "mixed_town.bag")]
    assert main([*logs, "--out", str(tmp_path / "one"), "--quiet"]) == 2
    assert main([*logs, "--out", str(tmp_path / "two"), "--quiet", "--jobs", "2"]) == 2

    def summary(name: str) -> list[dict[str, object]]:
        run = json.loads((tmp_path / name / "run-summary.json").read_text())
        return [{k: v for k, v in b.items() if k not in ("seconds", "output")} for b in run["bags"]]

    assert summary("one") == summary("two")  # in the order given, broken log included
    assert [b["status"] for b in summary("two")] == ["ok", "failed", "ok"]
    for bag in ("town_grid_100.bag", "mixed_town.bag"):
        for name in ("findings.csv", "frames.csv"):
            one = (tmp_path / "one" / bag / name).read_bytes()
            assert one == (tmp_path / "two" / bag / name).read_bytes(), (bag, name)


def test_jobs_stop_the_whole_run_on_a_config_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs = [str(SAMPLES / "clean_grid.bag"), str(SAMPLES / "town_grid_100.bag")]
    assert main([*logs, "--rules", "nope", "--jobs", "2", "--out", str(tmp_path)]) == 2
    _one_error_line(capsys.readouterr().err)
    run = json.loads((tmp_path / "run-summary.json").read_text())
    assert run["exit_code"] == 2 and "unknown rule pack 'nope'" in run["error"]
    assert [b["status"] for b in run["bags"]] == ["not audited", "not audited"]
    assert main([*logs, "--jobs", "0", "--out", str(tmp_path)]) == 2
    assert "--jobs 0" in capsys.readouterr().err


def test_train_options_come_from_the_training_config_without_torch() -> None:
    import subprocess
    import sys

    code = (
        "import sys, argparse\n"
        "from audit.train_args import add_train_arguments\n"
        "from perception.train_config import TrainConfig\n"
        "p = argparse.ArgumentParser(); add_train_arguments(p)\n"
        "a = p.parse_args(['tl_evidential', '--bags', 'x.bag'])\n"
        "d = TrainConfig()\n"
        "keys = ('epochs', 'seed', 'batch', 'lr', 'anneal_epochs', 'ood_weight', 'threads',\n"
        "        'balance', 'select')\n"
        "assert all(getattr(a, k) == getattr(d, k) for k in keys)\n"
        "assert 'torch' not in sys.modules, 'building the train options imported torch'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    from perception import train as ptrain

    assert (
        ptrain.SELECT == ("accuracy", "macro_f1") and ptrain.TrainConfig().select in ptrain.SELECT
    )


def test_logs_with_the_same_name_get_their_own_folders(tmp_path: Path) -> None:
    bag, mcap = SAMPLES / "clean_grid.bag", SAMPLES / "clean_grid.mcap"
    assert main([str(bag), str(mcap), "--out", str(tmp_path), "--quiet"]) == 0
    run = json.loads((tmp_path / "run-summary.json").read_text())
    # each log's folder is its own name, whatever else the run holds (issue 14, item 2)
    assert [b["bag"] for b in run["bags"]] == ["clean_grid.bag", "clean_grid.mcap"]
    for name in ("clean_grid.bag", "clean_grid.mcap"):
        assert (tmp_path / name / "report.md").is_file()


@pytest.mark.parametrize("name", ["clean_grid.bag", "clean_grid.mcap"])
def test_identity_a_clean_log_gives_no_findings_at_all(name: str, tmp_path: Path) -> None:
    assert main([str(SAMPLES / name), "--out", str(tmp_path), "--quiet"]) == 0
    run = json.loads((tmp_path / "run-summary.json").read_text())
    assert run["bags"][0]["findings"] == 0
    folder = tmp_path / run["bags"][0]["bag"]
    assert (folder / "findings.csv").read_text().count("\n") == 1  # the header only


def test_an_output_folder_that_cannot_be_made_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main([str(SAMPLES / "clean_grid.bag"), "--out", str(blocker / "sub"), "--quiet"]) == 2
    err = capsys.readouterr().err
    _one_error_line(err)
    assert "--out" in err


def test_a_folder_stands_for_the_logs_under_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from audit.ingest import find_logs

    drives = tmp_path / "drives"
    (drives / "b_night").mkdir(parents=True)
    (drives / ".hidden").mkdir()
    shutil.copy(SAMPLES / "clean_grid.bag", drives / "b_night" / "clean_grid.bag")
    shutil.copy(SAMPLES / "town_grid_100.bag", drives / "a.bag")
    shutil.copy(SAMPLES / "clean_grid.bag", drives / ".hidden" / "skipped.bag")
    (drives / "a.manifest.csv").write_text("not a log\n")
    rosbag2 = REALBAGS / "ros2+rosbag2/rosbag2_py/test/resources/mcap/talker"
    shutil.copytree(rosbag2, drives / "c_talker")  # one log: its .mcap is not searched apart
    out = drives / "out"  # the output folder may sit among the logs
    found = find_logs([drives], skip=[out])
    assert found == [drives / "a.bag", drives / "b_night" / "clean_grid.bag", drives / "c_talker"]

    assert main([str(drives), "--out", str(out), "--quiet"]) == 2  # the talker has no ego
    run = json.loads((out / "run-summary.json").read_text())
    assert [b["status"] for b in run["bags"]] == ["ok", "ok", "failed"]
    # a second night into the same folder reads the same logs, not the first night's outputs
    # (whose timeline.mcap files are reports), wherever the new output goes
    assert (out / "a.bag" / "timeline.mcap").is_file()
    assert find_logs([drives], skip=[tmp_path / "elsewhere"]) == found
    capsys.readouterr()

    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty), "--out", str(tmp_path / "e"), "--quiet"]) == 2
    err = capsys.readouterr().err
    _one_error_line(err)
    assert "no log in this folder" in err


@pytest.mark.parametrize(
    ("jobs", "how"),
    [("1", "sigterm"), ("2", "sigterm"), ("2", "ctrl-c to the whole group")],
)
def test_sigterm_stops_the_run_and_leaves_a_summary_of_what_got_done(
    jobs: str, how: str, tmp_path: Path
) -> None:
    # a scheduler's time limit: SIGTERM to the run after the first log is done, while others
    # run; or Ctrl-C in a terminal, which reaches the run and each of its workers
    import os
    import signal
    import subprocess
    import sys

    logs = sorted(str(p) for p in SAMPLES.iterdir() if p.suffix in (".bag", ".mcap")) * 3
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "audit", *logs, "--out", str(out), "--jobs", jobs],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell job has
    )
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if "finding(s) in" in line:
            if how == "sigterm":
                proc.send_signal(signal.SIGTERM)
            else:
                os.killpg(proc.pid, signal.SIGINT)
            break
    rest = proc.stderr.read()
    code, reason = (143, "stopped by SIGTERM") if how == "sigterm" else (130, "interrupted")
    assert proc.wait(timeout=60) == code, "".join(seen) + rest
    assert "Traceback" not in rest and rest.strip().endswith(f"audit: {reason}")
    run = json.loads((out / "run-summary.json").read_text())
    assert run["exit_code"] == code and run["error"] == reason
    statuses = [b["status"] for b in run["bags"]]
    assert len(statuses) == len(set(logs)) and "not audited" in statuses and "ok" in statuses
    # on disk: exactly the folders of the logs listed as done, each whole; no temp folder
    listed = {Path(b["output"]).name for b in run["bags"] if b["status"] == "ok"}
    assert f"The run stopped: {reason}." in (out / "index.md").read_text()
    on_disk = {p.name for p in out.iterdir()} - {"run-summary.json", "index.md"}
    assert on_disk == listed
    assert all((out / name / "report.md").is_file() for name in listed)


def _reasoning_worker_that_waits() -> None:
    import importlib
    import time

    # the module, not the function `datalog.reason` that its package exports under that name
    importlib.import_module("datalog.reason")._worker_signals()
    time.sleep(30)


def test_a_forked_reasoning_worker_ends_quietly_on_sigterm() -> None:
    # a scheduler signals the whole group: a worker must unwind (SystemExit releases the pool's
    # queue lock, on which terminate() would otherwise hang), not die mid-lock (-15), nor
    # raise the CLI's KeyboardInterrupt with a traceback (exit code 1)
    import importlib
    import multiprocessing
    import time

    importlib.import_module("datalog.reason")  # imported here: the child's import took 1.5 s
    proc = multiprocessing.get_context("fork").Process(target=_reasoning_worker_that_waits)
    proc.start()
    time.sleep(0.5)
    proc.terminate()
    proc.join(10)
    assert proc.exitcode == 143


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from audit import __version__

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"commonsense-audit {__version__}"


def _mask_now(index: int) -> tuple[list[int], bool]:
    import signal

    mask = sorted(int(s) for s in signal.pthread_sigmask(signal.SIG_BLOCK, []))
    return mask, signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_reasoning_workers_take_no_stop_signal_before_their_handlers(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A Ctrl-C that reached a freshly forked worker before its handlers were set raised in
    its start-up ("Exception ignored in _releaseLock"), and one that reached the parent inside
    fork's own hooks was swallowed: the run went on. Stress-measured: 5 of 60 runs. Now the
    stop signals stay blocked from before the fork until each side's handlers are in place."""
    import importlib
    import os
    import signal

    reason = importlib.import_module("datalog.reason")
    original = reason._worker_signals

    def recording_initializer() -> None:
        at_start = sorted(int(s) for s in signal.pthread_sigmask(signal.SIG_BLOCK, []))
        (tmp_path / f"{os.getpid()}.txt").write_text(json.dumps(at_start))
        original()

    monkeypatch.setattr(reason, "_worker_signals", recording_initializer)
    monkeypatch.setattr(reason, "_run_forked", _mask_now)
    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    results = reason._run_all([("", {}, [])] * 4, workers=2)
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before  # the parent's, restored
    starts = [json.loads(p.read_text()) for p in tmp_path.glob("*.txt")]
    assert len(starts) == 2
    for mask in starts:  # blocked while the worker started
        assert int(signal.SIGINT) in mask and int(signal.SIGTERM) in mask
    for mask, ignores_ctrl_c in results:  # then unblocked, Ctrl-C ignored (the parent's to act)
        assert int(signal.SIGINT) not in mask and int(signal.SIGTERM) not in mask
        assert ignores_ctrl_c


@pytest.mark.parametrize(
    "argv", [["explain", "traffic_light.red_contradicted"], ["list-rules"], ["--help"]]
)
def test_output_into_a_closed_pipe_stops_quietly(argv: list[str]) -> None:
    # `audit explain RULE | head -2`, made deterministic: the reader is gone before the first
    # write (with `head` it depends on timing whether the write comes after head exits)
    import os
    import subprocess
    import sys

    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "audit", *argv],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write)
    assert done.stderr == ""  # no BrokenPipeError traceback, no "Exception ignored" line
    # argparse itself swallows an OSError on writing its help (ArgumentParser._print_message)
    # and exits 0; what the commands print ends in the documented 141
    assert done.returncode == (0 if argv == ["--help"] else 141)


def test_rules_takes_one_pack_per_use_and_leaves_the_log_alone(tmp_path: Path) -> None:
    # `--rules traffic_light LOG` once took LOG for a second pack ("the following arguments
    # are required: LOG"); now --rules takes one pack, and is repeated for several
    bag = SAMPLES / "town_grid_100.bag"
    assert (
        main(["--rules", "traffic_light", str(bag), "--out", str(tmp_path / "a"), "--quiet"]) == 1
    )
    summary = json.loads((tmp_path / "a" / "town_grid_100.bag" / "summary.json").read_text())
    assert summary["inputs"]["rule_packs"] == ["traffic_light"]
    assert set(summary["per_rule"]) <= {
        "traffic_light.green_contradicted",
        "traffic_light.red_contradicted",
    }
    again = ["--rules", "obstacle", "--rules", "traffic_light", "--rules", "obstacle"]
    assert main([*again, str(bag), "--out", str(tmp_path / "b"), "--quiet"]) == 1
    summary = json.loads((tmp_path / "b" / "town_grid_100.bag" / "summary.json").read_text())
    assert summary["inputs"]["rule_packs"] == ["obstacle", "traffic_light"]  # named twice: once
    # the documented form, the option after the logs, still works
    assert main([str(bag), "--out", str(tmp_path / "c"), "--quiet", "--rules", "obstacle"]) == 0
