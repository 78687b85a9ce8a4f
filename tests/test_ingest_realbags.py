"""Every vendored real bag (tests/data/realbags/): honest coverage, or one IngestError line."""

from __future__ import annotations

from pathlib import Path

import pytest
from testdata import REALBAGS

from audit.errors import IngestError
from audit.ingest import read_log
from audit.ingest.formats import open_container
from audit.ingest.tables import DEFAULT_TOPICS, Role

RB2 = "ros2+rosbag2/"
# (path, ego topic to remap or None, frames expected; None: IngestError expected)
CASES: list[tuple[str, str | None, int | None]] = [
    ("cra-ros-pkg+robot_localization/test/test1.bag", "/husky_velocity_controller/odom", 3952),
    ("cra-ros-pkg+robot_localization/test/test2.bag", "/jackal_velocity_controller/odom", 3060),
    ("embarktrucks+embag/test/test.bag", "/base_pose_ground_truth", 5),
    ("embarktrucks+embag/test/test_2.bag", None, None),
    ("embarktrucks+embag/test/array_test.bag", None, None),
    ("nobleo+rviz_satellite/sample.bag", None, None),
    ("cruise-automation+rosbag.js/fixtures/example.bag", None, None),
    ("cruise-automation+rosbag.js/fixtures/example-bz2.bag", None, None),
    ("cruise-automation+rosbag.js/fixtures/example-lz4.bag", None, None),
    ("cruise-automation+rosbag.js/fixtures/example-unsorted-chunks.bag", None, None),
    ("cruise-automation+rosbag.js/fixtures/no-messages.bag", None, None),
    ("cruise-automation+rosbag.js/fixtures/empty-file.bag", None, None),
    (RB2 + "rosbag2_tests/resources/mcap/cdr_test", None, None),
    (RB2 + "rosbag2_tests/resources/mcap/cdr_test/cdr_test_0.mcap", None, None),
    (RB2 + "rosbag2_tests/resources/sqlite3/cdr_test", None, None),
    (RB2 + "rosbag2_tests/resources/sqlite3/cdr_test/cdr_test_0.db3", None, None),
    (RB2 + "rosbag2_py/test/resources/mcap/talker", "/topic", None),
    (RB2 + "rosbag2_py/test/resources/mcap/talker/talker.mcap", None, None),
    (RB2 + "rosbag2_py/test/resources/sqlite3/talker", "/topic", None),
    (RB2 + "rosbag2_py/test/resources/sqlite3/talker/talker.db3", None, None),
    (RB2 + "rosbag2_cpp/test/rosbag2_cpp/bags/only_topics.mcap", None, None),
    (RB2 + "rosbag2_cpp/test/rosbag2_cpp/bags/topics_and_services.db3", None, None),
    (RB2 + "rosbag2_tests/resources/mcap/bag_with_topics_and_service_events", None, None),
    (RB2 + "ros2bag/test/resources/empty_bag", None, None),
    (RB2 + "rosbag2_tests/resources/sqlite3/wrong_rmw_test", None, None),
    (RB2 + "rosbag2_tests/resources/sqlite3/wrong_rmw_test/wrong_rmw_test_0.db3", None, None),
]


@pytest.mark.parametrize(("rel", "ego", "frames"), CASES, ids=[c[0] for c in CASES])
def test_realbag(rel: str, ego: str | None, frames: int | None) -> None:
    path = REALBAGS / rel
    topics = dict(DEFAULT_TOPICS)
    if ego is not None:
        topics[Role.EGO_ODOMETRY] = ego
    if frames is None:
        with pytest.raises(IngestError) as err:
            read_log(path, topics)
        text = str(err.value)
        assert str(path) in text and "\n" not in text
        return
    t = read_log(path, topics)
    assert t.n_frames == frames
    assert t.ego.stamp_ns.is_monotonic_increasing
    assert t.ego.speed_mps.notna().all()
    assert set(t.coverage) == set(Role)
    assert not t.coverage[Role.OBJECTS].present and len(t.objects) == 0
    assert any("traffic_light_info" in w for w in t.warnings)


def test_folder_with_qos_mismatch_reads_the_bare_file() -> None:
    path = REALBAGS / RB2 / "rosbag2_py/test/resources/mcap/talker"
    c = open_container(path)
    try:
        got = [decode(raw).data for _, _, decode, raw in c.messages("/topic")]
    finally:
        c.close()
    assert len(got) == 10 and all(isinstance(s, str) for s in got)
    assert any("read the data file instead" in n for n in c.notes)


def test_service_event_schemas_cost_only_their_topics() -> None:
    path = REALBAGS / RB2 / "rosbag2_tests/resources/mcap/bag_with_topics_and_service_events"
    c = open_container(path)
    try:
        plain = [decode(raw) for _, _, decode, raw in c.messages("/test_topic1")]
    finally:
        c.close()
    assert len(plain) == 1


def test_ros1_topic_on_several_connections_is_one_topic() -> None:
    c = open_container(REALBAGS / "embarktrucks+embag/test/test_2.bag")
    try:
        assert c.channels()["chatter"].msgcount == 2
        assert len(list(c.messages("chatter"))) == 2
    finally:
        c.close()


def test_every_case_is_vendored_and_every_vendored_log_is_a_case() -> None:
    # a missing file would also raise IngestError naming its path: the cases above would pass
    missing = [rel for rel, _, _ in CASES if not (REALBAGS / rel).exists()]
    assert not missing, f"not vendored under {REALBAGS}: {missing}"
    logs = {
        p.relative_to(REALBAGS).as_posix()
        for p in REALBAGS.rglob("*")
        if p.is_file() and p.suffix in (".bag", ".mcap", ".db3")
    }
    folders = {p.parent.relative_to(REALBAGS).as_posix() for p in REALBAGS.rglob("metadata.yaml")}
    cased = {rel for rel, _, _ in CASES}
    # each rosbag2 folder is a case; its storage file is one too where it is read bare
    assert folders <= cased
    assert {rel for rel in logs if Path(rel).parent.as_posix() not in folders} <= cased
