"""A log's output folder and `bag` value depend only on that log (issue 14, item 2)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from audit.cli import main
from audit.errors import ConfigError
from audit.run.identity import MAX_NAME_BYTES, find_logs_with_roots, identities, log_identity

SAMPLES = Path(__file__).resolve().parents[1] / "sample_bags"


def test_a_named_log_is_its_file_name_with_the_extension() -> None:
    assert log_identity(Path("/x/y/clean_grid.bag")) == "clean_grid.bag"
    assert log_identity(Path("/x/y/clean_grid.mcap")) == "clean_grid.mcap"
    assert log_identity(Path("drives/drive_07")) == "drive_07"


def test_a_found_log_is_its_path_under_the_root() -> None:
    root = Path("/data/drives")
    assert log_identity(root / "2026-12-13" / "town.bag", root) == "2026-12-13+town.bag"


def test_escapes_keep_it_one_to_one_and_safe() -> None:
    root = Path("/r")
    # a folder separator and a literal "+" never meet
    assert log_identity(root / "a" / "b.bag", root) != log_identity(root / "a+b.bag", root)
    assert log_identity(root / "a+b.bag", root) == "a%2Bb.bag"
    assert log_identity(Path(".hidden.bag")) == "%2Ehidden.bag"
    assert log_identity(Path("50%.bag")) == "50%25.bag"
    long = log_identity(Path("x" * 300 + ".bag"))
    assert len(long.encode()) <= MAX_NAME_BYTES and "~" in long
    assert long != log_identity(Path("x" * 301 + ".bag"))


@given(st.lists(st.text(min_size=1, max_size=12), min_size=1, max_size=3))
def test_identity_is_a_single_safe_folder_name(parts: list[str]) -> None:
    parts = [p.replace("/", "_").replace("\x00", "0") for p in parts]
    if any(p in (".", "..", "") for p in parts):
        return
    name = log_identity(Path("/root", *parts), Path("/root"))
    assert "/" not in name and "\x00" not in name and not name.startswith(".")
    assert len(name.encode("utf-8", "surrogateescape")) <= MAX_NAME_BYTES


def test_two_different_logs_with_one_identity_are_one_config_error(tmp_path: Path) -> None:
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "x.bag").write_bytes(b"")
    with pytest.raises(ConfigError, match=r"x\.bag.*name the folder"):
        identities([(tmp_path / "a" / "x.bag", None), (tmp_path / "b" / "x.bag", None)])
    found = find_logs_with_roots([tmp_path / "a" / "x.bag", tmp_path / "a" / "x.bag"])
    assert found == [(tmp_path / "a" / "x.bag", None)]  # the same file named twice: once


def test_the_folder_does_not_depend_on_the_other_logs(tmp_path: Path) -> None:
    bag, mcap = SAMPLES / "clean_grid.bag", SAMPLES / "clean_grid.mcap"
    assert main([str(bag), "--out", str(tmp_path / "alone"), "--quiet"]) == 0
    assert main([str(bag), str(mcap), "--out", str(tmp_path / "both"), "--quiet"]) == 0
    alone = json.loads((tmp_path / "alone" / "run-summary.json").read_text())
    both = json.loads((tmp_path / "both" / "run-summary.json").read_text())
    assert alone["bags"][0]["bag"] == both["bags"][0]["bag"] == "clean_grid.bag"
    assert both["bags"][1]["bag"] == "clean_grid.mcap"
    header = (tmp_path / "alone" / "clean_grid.bag" / "findings.csv").read_text()
    assert header == (tmp_path / "both" / "clean_grid.bag" / "findings.csv").read_text()


def test_a_folder_argument_names_logs_by_their_path_under_it(tmp_path: Path) -> None:
    drives = tmp_path / "drives"
    (drives / "night_1").mkdir(parents=True)
    (drives / "night_2").mkdir()
    for night in ("night_1", "night_2"):
        shutil.copy(SAMPLES / "clean_grid.bag", drives / night / "clean_grid.bag")
    out = tmp_path / "out"
    assert main([str(drives), "--out", str(out), "--quiet"]) == 0
    run = json.loads((out / "run-summary.json").read_text())
    names = [b["bag"] for b in run["bags"]]
    assert names == ["night_1+clean_grid.bag", "night_2+clean_grid.bag"]
    assert all((out / n / "report.md").is_file() for n in names)
