"""A recording cut off mid-drive (no ROS1 index, no MCAP footer) costs its tail, not the log."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from testdata import REALBAGS

from audit.cli import main
from audit.errors import IngestError
from audit.ingest import read_log
from audit.ingest.tables import DEFAULT_TOPICS

SAMPLES = Path(__file__).resolve().parents[1] / "sample_bags"


def _cut(src: Path, dest: Path, share: float) -> Path:
    data = src.read_bytes()
    dest.write_bytes(data[: int(len(data) * share)])
    return dest


@pytest.mark.parametrize("name", ["town_grid_100.bag", "town_spider_200_rain.mcap"])
@pytest.mark.parametrize("share", [0.3, 0.6, 0.9])
def test_a_cut_off_log_reads_its_front(name: str, share: float, tmp_path: Path) -> None:
    full = read_log(SAMPLES / name, DEFAULT_TOPICS)
    cut = read_log(_cut(SAMPLES / name, tmp_path / name, share), DEFAULT_TOPICS)
    assert 0 < cut.n_frames <= full.n_frames
    if share < 0.9:
        assert cut.n_frames < full.n_frames
    # the frames read are the drive's first ones, message for message
    n = cut.n_frames
    assert np.array_equal(cut.stamps_ns, full.stamps_ns[:n])
    assert np.allclose(cut.ego["x_m"].to_numpy(), full.ego["x_m"].to_numpy()[:n])
    labels = "/labels/traffic_light"
    assert len(cut.light_claims[labels]) > 0
    notes = [w for w in cut.warnings if "cut off" in w]
    assert len(notes) == 1 and str(tmp_path / name) in notes[0]
    # an intact log takes the normal path and says nothing of the kind
    assert not [w for w in full.warnings if "cut off" in w]


def test_the_cut_inside_a_compressed_chunk_still_yields_its_whole_records(
    tmp_path: Path,
) -> None:
    # the sample's first lz4 chunk holds frames 0 to 132: cut inside it, some still read
    cut = read_log(_cut(SAMPLES / "town_grid_100.bag", tmp_path / "c.bag", 0.2), DEFAULT_TOPICS)
    assert 0 < cut.n_frames < 133


@pytest.mark.parametrize(
    ("name", "head"),
    [("x.bag", b"#ROSBAG V2.0\n" + b"\x07" * 40), ("x.mcap", b"\x89MCAP0\r\n" + b"\x00" * 40)],
)
def test_nothing_recoverable_keeps_the_readers_own_error(
    name: str, head: bytes, tmp_path: Path
) -> None:
    path = tmp_path / name
    path.write_bytes(head)
    with pytest.raises(IngestError) as err:
        read_log(path, DEFAULT_TOPICS)
    text = str(err.value)
    assert str(path) in text and "cannot open the log" in text and "\n" not in text


def test_a_nightly_run_audits_the_cut_off_log_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _cut(SAMPLES / "town_grid_100.bag", tmp_path / "crashed.bag", 0.9)
    assert main([str(bag), "--out", str(tmp_path / "out")]) == 1
    # the log's line in the job's output points at the warning
    assert (
        f"{bag}: 2 finding(s) in 367 frames, 1 warning(s) in the report" in capsys.readouterr().err
    )
    run = json.loads((tmp_path / "out" / "run-summary.json").read_text())
    entry = run["bags"][0]
    assert entry["status"] == "ok" and entry["findings"] >= 1
    assert [w for w in entry["warnings"] if "recording was cut off" in w]
    assert "recording was cut off" in (tmp_path / "out" / "crashed.bag" / "report.md").read_text()


@pytest.mark.parametrize("name", ["town_grid_100.bag", "town_spider_200_rain.mcap"])
def test_a_damaged_record_ends_the_scan_not_the_log(name: str, tmp_path: Path) -> None:
    data = bytearray((SAMPLES / name).read_bytes())
    data = data[: int(len(data) * 0.7)]
    start = int(len(data) * 0.65)  # garbage lengths inside the later part of the file
    data[start : start + 64] = b"\xff" * 64
    path = tmp_path / f"damaged{Path(name).suffix}"
    path.write_bytes(bytes(data))
    t = read_log(path, DEFAULT_TOPICS)
    assert t.n_frames > 0 and [w for w in t.warnings if "cut off (or damaged)" in w]


@pytest.mark.parametrize("form", ["rosbag2-mcap", "mcap"])
def test_the_cut_inside_an_mcap_chunk_still_yields_its_front(form: str, tmp_path: Path) -> None:
    # a small recording is one (zstd) chunk: a cut inside it must not lose everything; in a
    # rosbag2 folder the data file is read bare, and recovered the same way
    from bagfactory import BagSpec, write_bag

    path = write_bag(tmp_path / "r2", BagSpec(frames=300), form)
    data_file = next(path.glob("*.mcap")) if path.is_dir() else path
    data = data_file.read_bytes()
    data_file.write_bytes(data[: int(len(data) * 0.6)])
    t = read_log(path, DEFAULT_TOPICS)
    assert 100 < t.n_frames < 300
    assert [w for w in t.warnings if "cut off" in w]


def test_a_recovered_mcap_keeps_its_messages_in_the_file(tmp_path: Path) -> None:
    from audit.ingest.recover import recover_mcap

    cut = _cut(SAMPLES / "town_spider_200_rain.mcap", tmp_path / "c.mcap", 0.6)
    container = recover_mcap(cut, "test")
    try:
        payloads = [p for msgs in container._messages.values() for _, p in msgs]
        # (chunk, start, end) references into the mapped file, not copies of the bytes
        assert payloads and all(isinstance(p, tuple) for p in payloads)
        conns = container.connections()
        first = next(raw for _, _, raw in container.raw(conns))
        assert isinstance(first, bytes) and len(first) > 0
    finally:
        container.close()


def _messages(container: Any) -> list[tuple[str, int, str]]:
    """(topic, stamp, sha256 of the bytes) of every message, over all connections at once."""
    conns = container.connections()
    return [(c.topic, ns, hashlib.sha256(raw).hexdigest()) for c, ns, raw in container.raw(conns)]


@pytest.mark.parametrize("share", [0.3, 0.6, 0.9])
@pytest.mark.parametrize("form", ["rosbag2", "db3"])
def test_a_cut_off_db3_reads_its_front(form: str, share: float, tmp_path: Path) -> None:
    # bgr8 frames of 9,216 bytes: each overflows its page onto two more (4 KB pages)
    from bagfactory import BagSpec, write_bag

    spec = BagSpec(frames=120, camera="bgr8", image_size=(64, 48))
    path = write_bag(tmp_path / "r2", spec, form)
    full = read_log(path, DEFAULT_TOPICS)
    data_file = next(path.glob("*.db3")) if path.is_dir() else path
    data = data_file.read_bytes()
    data_file.write_bytes(data[: int(len(data) * share)])
    cut = read_log(path, DEFAULT_TOPICS)
    n = cut.n_frames
    assert 0 < n < full.n_frames
    assert np.array_equal(cut.stamps_ns, full.stamps_ns[:n])
    assert np.allclose(cut.ego["x_m"].to_numpy(), full.ego["x_m"].to_numpy()[:n])
    assert cut.camera is not None and full.camera is not None
    got = np.concatenate([images for _, images in cut.camera.iter_batches(64)])
    want = np.concatenate([images for _, images in full.camera.iter_batches(64)])
    assert len(got) > 0 and np.array_equal(got, want[: len(got)])
    notes = [w for w in cut.warnings if "cut off" in w]
    assert len(notes) == 1 and "SQLite cannot read it" in notes[0]


def test_a_recovered_log_yields_every_message_with_its_own_connection(tmp_path: Path) -> None:
    """Reading all connections at once (not topic by topic) gives each message its own
    connection: the recovered file's messages are the intact reader's, one for one."""
    from bagfactory import BagSpec, write_bag

    from audit.ingest.formats import open_container
    from audit.ingest.recover import recover_db3, recover_ros1

    spec = BagSpec(frames=60, camera="bgr8", image_size=(64, 48))
    db3 = write_bag(tmp_path / "a", spec, "db3")
    bag = write_bag(tmp_path / "b", spec, "ros1")
    for path, recover in ((db3, recover_db3), (bag, recover_ros1)):
        intact, recovered = open_container(path), recover(path, "test")
        try:
            want, got = _messages(intact), _messages(recovered)
            assert len({t for t, _, _ in got}) > 2  # several topics in one stream
            assert sorted(got) == sorted(want)
        finally:
            intact.close()
            recovered.close()


def test_a_cut_sqlite_file_that_is_no_rosbag_keeps_the_readers_error(tmp_path: Path) -> None:
    import sqlite3

    path = tmp_path / "other.db3"
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE t (x BLOB)")
        db.executemany("INSERT INTO t VALUES (?)", [(bytes(3000),)] * 200)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(IngestError) as err:
        read_log(path, DEFAULT_TOPICS)
    assert str(path) in str(err.value) and "damaged SQLite file" in str(err.value)


def test_a_cut_real_rosbag2_db3_is_recovered_or_refused_in_one_line(tmp_path: Path) -> None:
    src = REALBAGS / "ros2+rosbag2/rosbag2_tests/resources/sqlite3/cdr_test/cdr_test_0.db3"
    data = src.read_bytes()
    for share in (0.5, 0.8):
        path = tmp_path / f"cut{share}.db3"
        path.write_bytes(data[: int(len(data) * share)])
        try:
            t = read_log(path, {})
        except IngestError as err:
            assert "\n" not in str(err) and str(path) in str(err)
        else:
            assert [w for w in t.warnings if "cut off" in w]


def test_a_db3_cell_with_an_absurd_payload_size_is_skipped_at_once() -> None:
    """A damaged cell claiming 2^56 bytes over an overflow chain that points at itself: the
    reader gives up on it instead of following the chain for ever."""
    import struct

    from audit.ingest.recover.db3 import _Pages

    page = 4096
    buf = bytearray(page * 3)
    buf[:16] = b"SQLite format 3\x00"
    struct.pack_into(">H", buf, 16, page)
    leaf = page  # page 2: a table leaf page with one cell
    buf[leaf] = 0x0D
    struct.pack_into(">H", buf, leaf + 3, 1)
    struct.pack_into(">H", buf, leaf + 8, 100)
    cell = leaf + 100
    buf[cell : cell + 9] = b"\xff" * 8 + b"\x01"  # payload size varint: 2^56 and more
    buf[cell + 9] = 1  # rowid 1
    struct.pack_into(">I", buf, cell + 10 + 489, 2)  # its overflow chain: page 2, again
    assert _Pages(bytes(buf)).record(cell) is None
