"""A freshly simulated short bag conforms to the log contract, in both containers."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from audit.ingest.tables import DEFAULT_TOPICS, Role
from audit.sim import SimConfig, simulate

EXPECTED = {
    DEFAULT_TOPICS[Role.EGO_ODOMETRY]: "nav_msgs/msg/Odometry",
    DEFAULT_TOPICS[Role.EGO_INFO]: "carla_msgs/msg/CarlaEgoVehicleInfo",
    DEFAULT_TOPICS[Role.OBJECTS]: "derived_object_msgs/msg/ObjectArray",
    DEFAULT_TOPICS[Role.CAMERA_COMPRESSED]: "sensor_msgs/msg/CompressedImage",
    DEFAULT_TOPICS[Role.LIGHT_INFO]: "carla_msgs/msg/CarlaTrafficLightInfoList",
    DEFAULT_TOPICS[Role.LIGHT_STATUS]: "carla_msgs/msg/CarlaTrafficLightStatusList",
    DEFAULT_TOPICS[Role.JUNCTIONS]: "audit_msgs/msg/JunctionArray",
    DEFAULT_TOPICS[Role.LABEL_LIGHT]: "audit_msgs/msg/TrafficLightClaim",
    DEFAULT_TOPICS[Role.LABEL_OBJECTS]: "derived_object_msgs/msg/ObjectArray",
    DEFAULT_TOPICS[Role.TRUTH_LIGHT]: "audit_msgs/msg/TrafficLightClaim",
    DEFAULT_TOPICS[Role.TRUTH_OBJECTS]: "derived_object_msgs/msg/ObjectArray",
}


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    pytest.importorskip("libsumo")
    out = tmp_path_factory.mktemp("sim") / "short.bag"
    cfg = SimConfig(
        scenario="intersection",
        vehicles=40,
        duration_s=20.0,
        seed=5,
        out=out,
        container="both",
        flip_rate_per_min=6.0,
        warmup_s=5.0,
    )
    paths = simulate(cfg)
    return [p for p in paths if p.suffix in (".bag", ".mcap")]


def _read(path: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return out


def check_conforms(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Topics and types exactly the contract's; every message decodes; stamps rise."""
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types == EXPECTED
    msgs = _read(path)
    for topic, items in msgs.items():
        stamps = [t for t, _ in items]
        assert stamps == sorted(stamps), topic
        if topic == DEFAULT_TOPICS[Role.EGO_ODOMETRY]:
            assert len(set(stamps)) == len(stamps)
            assert all(m.header.frame_id == "map" for _, m in items)  # type: ignore[attr-defined]
    n = len(msgs[DEFAULT_TOPICS[Role.EGO_ODOMETRY]])
    assert n > 0
    for role in (Role.LABEL_LIGHT, Role.TRUTH_LIGHT, Role.OBJECTS, Role.CAMERA_COMPRESSED):
        assert len(msgs[DEFAULT_TOPICS[role]]) == n, role
    for role in (Role.EGO_INFO, Role.LIGHT_INFO, Role.JUNCTIONS):
        assert len(msgs[DEFAULT_TOPICS[role]]) == 1, role
    return msgs


def test_both_containers_conform(bags: list[Path]) -> None:
    assert sorted(p.suffix for p in bags) == [".bag", ".mcap"]
    for path in bags:
        check_conforms(path)


def test_mcap_opens_with_mcap_package(bags: list[Path]) -> None:
    path = next(p for p in bags if p.suffix == ".mcap")
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        topics = {ch.topic for ch in summary.channels.values()}
        schemas = {s.name for s in summary.schemas.values()}
        assert topics == set(EXPECTED)
        assert set(EXPECTED.values()) <= schemas
        assert all(s.data for s in summary.schemas.values())  # definitions embedded
        assert sum(1 for _ in reader.iter_messages()) > 0


def test_containers_hold_the_same_content(bags: list[Path]) -> None:
    a, b = (_read(p) for p in sorted(bags))
    assert a.keys() == b.keys()
    for topic in a:
        assert [t for t, _ in a[topic]] == [t for t, _ in b[topic]], topic
    odo = DEFAULT_TOPICS[Role.EGO_ODOMETRY]
    xa = [m.pose.pose.position.x for _, m in a[odo]]  # type: ignore[attr-defined]
    xb = [m.pose.pose.position.x for _, m in b[odo]]  # type: ignore[attr-defined]
    assert xa == xb


def _in_trigger(light: object, x: float, y: float) -> bool:
    pose = light.transform  # type: ignore[attr-defined]
    q = pose.orientation
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
    c, s = math.cos(yaw), math.sin(yaw)
    box = light.trigger_volume  # type: ignore[attr-defined]
    cx = pose.position.x + c * box.center.x - s * box.center.y
    cy = pose.position.y + s * box.center.x + c * box.center.y
    dx, dy = x - cx, y - cy
    along, across = c * dx + s * dy, -s * dx + c * dy
    return abs(along) <= box.size.x / 2 + 1e-6 and abs(across) <= box.size.y / 2 + 1e-6


def test_governing_light_is_listed_and_its_volume_holds_the_ego(bags: list[Path]) -> None:
    msgs = _read(bags[0])
    info = msgs[DEFAULT_TOPICS[Role.LIGHT_INFO]][0][1]
    lights = {li.id: li for li in info.traffic_lights}  # type: ignore[attr-defined]
    odo = msgs[DEFAULT_TOPICS[Role.EGO_ODOMETRY]]
    truth = msgs[DEFAULT_TOPICS[Role.TRUTH_LIGHT]]
    governed = 0
    for (_, o), (_, claim) in zip(odo, truth):
        if not claim.has_light:  # type: ignore[attr-defined]
            assert claim.light_id == 0  # type: ignore[attr-defined]
            continue
        governed += 1
        light = lights[claim.light_id]  # type: ignore[attr-defined]
        p = o.pose.pose.position  # type: ignore[attr-defined]
        assert _in_trigger(light, p.x, p.y)
    assert governed > 0  # the short drive reaches at least one light


def test_ego_not_in_object_list(bags: list[Path]) -> None:
    msgs = _read(bags[0])
    ego_id = msgs[DEFAULT_TOPICS[Role.EGO_INFO]][0][1].id  # type: ignore[attr-defined]
    for _, arr in msgs[DEFAULT_TOPICS[Role.OBJECTS]]:
        ids = [o.id for o in arr.objects]  # type: ignore[attr-defined]
        assert ego_id not in ids
        assert len(ids) == len(set(ids))
