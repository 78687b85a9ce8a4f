"""Only regular files are opened as data (issue 13, item 3): a FIFO or a device named as a log,
or standing as the data file of a rosbag2 folder, is refused with one line naming it, beside a
good log, in a subprocess under the limits of tests/hostile.py (a FIFO opened would block
until its 60 s timeout, and SQLite's open of one would not even let SIGTERM through).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from bagfactory import BagSpec, write_bag
from hostile import OBJECTS, assert_failed_alone, good_log, run_cli


def _fifo_in_place_of(data: Path) -> None:
    data.unlink()
    os.mkfifo(data)


@pytest.mark.parametrize("form", ["rosbag2", "rosbag2-mcap"])
def test_a_fifo_as_the_data_file_of_a_rosbag2_folder_is_refused(tmp_path: Path, form: str) -> None:
    folder = write_bag(tmp_path / f"fifo_{form}", BagSpec(frames=10, objects=OBJECTS), form)
    suffix = ".mcap" if form == "rosbag2-mcap" else ".db3"
    (data,) = folder.glob(f"*{suffix}")
    _fifo_in_place_of(data)
    good = good_log(tmp_path)
    run = run_cli([str(folder), str(good)], tmp_path / "out")
    entry = assert_failed_alone(run, folder, good, "IngestError")
    assert str(data) in entry["error"] and "a FIFO" in entry["error"], entry


def test_a_fifo_the_metadata_names_under_another_suffix_is_refused(tmp_path: Path) -> None:
    # rosbags opens each file metadata.yaml names, whatever its suffix
    folder = write_bag(tmp_path / "renamed", BagSpec(frames=10, objects=OBJECTS), "rosbag2")
    (data,) = folder.glob("*.db3")
    meta = folder / "metadata.yaml"
    meta.write_text(meta.read_text().replace(data.name, "storage.bin"))
    data.unlink()
    os.mkfifo(folder / "storage.bin")
    good = good_log(tmp_path)
    run = run_cli([str(folder), str(good)], tmp_path / "out")
    entry = assert_failed_alone(run, folder, good, "IngestError")
    assert "storage.bin" in entry["error"] and "a FIFO" in entry["error"], entry


@pytest.mark.parametrize(
    ("name", "kind"), [("fifo.bag", "a FIFO"), ("zero.mcap", "a character device")]
)
def test_a_fifo_or_a_device_named_as_a_log_is_refused_by_its_kind(
    tmp_path: Path, name: str, kind: str
) -> None:
    bad = tmp_path / name
    if kind == "a FIFO":
        os.mkfifo(bad)
    else:
        bad.symlink_to("/dev/zero")  # links are followed: what counts is what they point at
    good = good_log(tmp_path)
    run = run_cli([str(bad), str(good)], tmp_path / "out")
    entry = assert_failed_alone(run, bad, good, "IngestError")
    assert kind in entry["error"], entry


@pytest.mark.parametrize("which", ["config", "pack rules", "pack metadata"])
def test_a_fifo_as_the_config_or_a_rule_pack_file_is_refused(tmp_path: Path, which: str) -> None:
    import shutil

    packs = Path(__file__).resolve().parents[1] / "datalog" / "packs"
    for suffix in (".dl", ".toml"):
        shutil.copy(packs / f"traffic_light{suffix}", tmp_path / f"mine{suffix}")
    args = [str(good_log(tmp_path)), "--rules", str(tmp_path / "mine.dl")]
    if which == "config":
        fifo = tmp_path / "fifo.toml"
        os.mkfifo(fifo)
        args += ["--config", str(fifo)]
    else:
        fifo = tmp_path / ("mine.dl" if which == "pack rules" else "mine.toml")
        _fifo_in_place_of(fifo)
    run = run_cli(args, tmp_path / "out")
    assert run.code == 2 and "Traceback" not in run.stderr, run.stderr
    (line,) = run.error_lines()
    assert str(fifo) in line and "not a regular file" in line, line
