"""One bad log fails alone (issue 13, item 2): hostile logs built here, each audited beside a
good one in a subprocess under a 2 GB address-space limit and a 60 s timeout (tests/hostile.py).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from bagfactory import BagSpec, frame_image, write_bag
from hostile import OBJECTS, assert_failed_alone, assert_partial, good_log, png_bomb, run_cli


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


# raw images whose declared size is none, or one that would allocate 768 GiB per batch
RAW_SIZES = {"0x0": (0, 0), "width_0": (0, 24), "65536x65536": (65536, 65536)}


def test_raw_images_of_a_hostile_size_cost_the_camera_not_the_run(tmp_path: Path) -> None:
    bad = [
        write_bag(
            tmp_path / f"raw_{name}.bag",
            BagSpec(frames=10, objects=OBJECTS, camera="bgr8", image_declared=size),
        )
        for name, size in RAW_SIZES.items()
    ]
    good = good_log(tmp_path, camera="bgr8")
    run = run_cli([*map(str, bad), str(good), "--perception"], tmp_path / "out")
    for log in bad:
        assert_partial(run, log, good, "refused by their size")
        assert run.entry(log)["claim_sources"] == []  # no camera left: nothing to audit, said so
    assert run.entry(good)["claim_sources"] == ["offline/traffic_light"]


def test_a_png_bomb_as_the_first_image_is_refused_by_its_header(tmp_path: Path) -> None:
    import cv2

    bomb = png_bomb()
    assert len(bomb) < 1_500_000

    def payload(i: int) -> bytes:  # frame 0 is the bomb, every other one a 32 x 24 PNG
        if i == 0:
            return bomb
        ok, buf = cv2.imencode(".png", frame_image(32, 24, i))
        assert ok
        return bytes(buf.tobytes())

    spec = BagSpec(frames=10, objects=OBJECTS, camera="png", image_data=payload)
    bad = write_bag(tmp_path / "png_bomb.bag", spec)
    good = good_log(tmp_path, camera="png")
    run = run_cli([str(bad), str(good), "--perception"], tmp_path / "out")
    assert_partial(run, bad, good, "20000x20000")
    assert run.entry(bad)["claim_sources"] == ["offline/traffic_light"]  # the other 9 frames
    assert run.peak_rss_mb < 1000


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
    assert traceback == tmp_path / "out" / "buggy.bag" / "traceback.txt"
    text = traceback.read_text(encoding="utf-8")
    assert text.startswith("Traceback") and "_buggy" in text
    assert run.summary["exit_code"] == 2 and run.summary["failed"] == 1


def test_image_headers_give_the_size_without_decoding() -> None:
    import cv2

    from audit.ingest.image_header import header_size, image_size_error

    for ext in (".png", ".jpg"):
        ok, buf = cv2.imencode(ext, frame_image(40, 30, 1))
        assert ok and header_size(buf.tobytes()) == (40, 30)
    ok, buf = cv2.imencode(".jpg", frame_image(40, 30, 1))
    jpeg = bytearray(buf.tobytes())
    sof = next(i for i in range(2, len(jpeg) - 1) if jpeg[i] == 0xFF and jpeg[i + 1] == 0xC0)
    jpeg[sof + 5 : sof + 9] = (65500).to_bytes(2, "big") * 2  # a header claiming 65500 x 65500
    assert header_size(bytes(jpeg)) == (65500, 65500)
    assert "over the limit" in image_size_error(65500, 65500)
    assert header_size(b"GIF89a") == (0, 0) and header_size(png_bomb(8, 8)[:20]) == (0, 0)


def test_a_db3_whose_schema_names_are_not_utf8_is_recovered_from_its_pages(
    tmp_path: Path,
) -> None:
    # found by bench/fuzz_hostile.py (seed 13, cases 305 and 829): Python's sqlite3 raised
    # UnicodeDecodeError reading sqlite_master, an unexpected failure with a traceback file
    log = write_bag(tmp_path / "names.db3", BagSpec(frames=30, objects=OBJECTS), "db3")
    data = bytearray(log.read_bytes())
    table = re.search(rb"table(\w+?)\1", bytes(data[:4096]))  # type, name, tbl_name
    assert table is not None
    data[table.start() + len(b"table")] = 0xD9  # the name's first byte: no UTF-8 starts so
    log.write_bytes(bytes(data))
    good = good_log(tmp_path)
    run = run_cli([str(log), str(good)], tmp_path / "out")
    assert_partial(run, log, good, "SQLite cannot read it (UnicodeDecodeError")
