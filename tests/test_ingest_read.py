"""read_log on bags written by tests/bagfactory.py: every container form, alignment, geometry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from bagfactory import (
    FORMS,
    BagSpec,
    JunctionSpec,
    LightSpec,
    ObjectSpec,
    straight_path,
    write_bag,
)

from audit.errors import IngestError
from audit.ingest import read_log
from audit.ingest.tables import (
    DEFAULT_TOPICS,
    EGO_COLUMNS,
    GOVERNING_COLUMNS,
    LIGHT_CLAIM_COLUMNS,
    LIGHT_COLUMNS,
    OBJECT_COLUMNS,
    Role,
)

LABELS = DEFAULT_TOPICS[Role.LABEL_LIGHT]


def _dtypes(df: object) -> dict[str, str]:
    return {k: str(v) for k, v in df.dtypes.items()}  # type: ignore[attr-defined]


def full_spec(frames: int = 12) -> BagSpec:
    claims = [(True, 7, 0)] * (frames // 2) + [(False, 0, 4)] * (frames - frames // 2)
    return BagSpec(
        frames=frames,
        objects=(ObjectSpec(1, x0_m=15.0, vx_mps=2.0), ObjectSpec(2, classification=4)),
        lights=(LightSpec(7, x_m=40.0, y_m=0.0, trigger_dx_m=-8.0),),
        light_claims={LABELS: claims},
        camera="jpeg",
        status={0: {7: 0}, 5: {7: 2}},
    )


@pytest.mark.parametrize("form", FORMS)
def test_each_form_round_trips(tmp_path: Path, form: str) -> None:
    spec = full_spec()
    path = write_bag(tmp_path / "log", spec, form)
    t = read_log(path, DEFAULT_TOPICS)
    assert t.n_frames == spec.frames
    assert _dtypes(t.ego) == EGO_COLUMNS
    assert _dtypes(t.objects) == OBJECT_COLUMNS
    assert _dtypes(t.lights) == LIGHT_COLUMNS
    assert _dtypes(t.governing) == GOVERNING_COLUMNS
    x, y, yaw, speed = spec.ego_path(3)
    row = t.ego.iloc[3]
    assert (row.x_m, row.y_m, row.speed_mps) == pytest.approx((x, y, speed))
    assert row.yaw_rad == pytest.approx(yaw)
    # ego (id 99) dropped from the evidence; two objects in every frame
    assert t.ego_id == 99
    assert sorted(t.objects.track_id.unique()) == [1, 2]
    assert len(t.objects) == 2 * spec.frames
    one = t.objects[(t.objects.track_id == 1) & (t.objects.frame == 4)].iloc[0]
    assert one.x_m == pytest.approx(15.0 + 2.0 * 0.4)
    assert (one.speed_mps, one.length_m, one.width_m) == pytest.approx((2.0, 4.5, 1.8))
    claims = t.light_claims[LABELS]
    assert _dtypes(claims) == LIGHT_CLAIM_COLUMNS
    assert claims.state.tolist()[:2] == ["red", "red"]
    assert claims.light_id.tolist()[-1] == 0 and not claims.has_light.iloc[-1]
    assert t.camera is not None and len(t.camera) == spec.frames
    frames, images = next(t.camera.iter_batches(4))
    assert images.shape == (4, 24, 32, 3) and frames.tolist() == [0, 1, 2, 3]
    assert t.junctions_approximated and len(t.junctions) == 1
    assert t.light_status is not None
    states = t.light_status.set_index("frame").state
    assert states.loc[4] == "red" and states.loc[5] == "green" and states.loc[11] == "green"
    assert set(t.coverage) == set(Role)
    assert t.coverage[Role.OBJECTS].matched_frames == spec.frames
    assert not t.coverage[Role.JUNCTIONS].present


def test_raw_image_encodings(tmp_path: Path) -> None:
    for enc in ("bgr8", "rgb8", "bgra8"):
        path = write_bag(tmp_path / enc, BagSpec(frames=3, camera=enc), "mcap")
        t = read_log(path, DEFAULT_TOPICS)
        assert t.camera is not None and t.camera.encoding == enc
        _, images = next(t.camera.iter_batches())
        assert images.shape == (3, 24, 32, 3)
        assert images[1, 0, 0].tolist() == [7, 0, 200]  # BGR whatever the wire order


def test_alignment_tolerance_and_unmatched(tmp_path: Path) -> None:
    # objects 40 ms late: matched at 60 ms tolerance, unmatched at 30 ms
    spec = BagSpec(frames=10, objects=(ObjectSpec(1),), objects_offset_ns=40_000_000)
    path = write_bag(tmp_path / "late", spec, "ros1")
    ok = read_log(path, DEFAULT_TOPICS, tolerance_ms=60.0)
    assert ok.coverage[Role.OBJECTS].matched_frames == 10
    assert ok.coverage[Role.OBJECTS].unmatched == 0
    assert (ok.objects.stamp_ns - ok.ego.stamp_ns[ok.objects.frame].to_numpy() == 40_000_000).all()
    strict = read_log(path, DEFAULT_TOPICS, tolerance_ms=30.0)
    assert strict.coverage[Role.OBJECTS].matched_frames == 0
    assert strict.coverage[Role.OBJECTS].unmatched == 10
    assert strict.coverage[Role.OBJECTS].messages == 10
    assert len(strict.objects) == 0


def test_sparse_objects_leave_frames_empty(tmp_path: Path) -> None:
    spec = BagSpec(frames=10, objects=(ObjectSpec(1),), objects_every=3)
    t = read_log(write_bag(tmp_path / "sparse", spec, "db3"), DEFAULT_TOPICS)
    assert sorted(t.objects.frame.tolist()) == [0, 3, 6, 9]
    assert t.coverage[Role.OBJECTS].matched_frames == 4


def test_latched_topics_carry_forward(tmp_path: Path) -> None:
    # info, vehicle_info and junctions are written once, before the first frame
    junction = JunctionSpec(3, ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0)))
    spec = BagSpec(frames=8, lights=(LightSpec(1, 50.0, 0.0),), junctions=(junction,))
    t = read_log(write_bag(tmp_path / "latched", spec, "ros1"), DEFAULT_TOPICS)
    assert t.coverage[Role.LIGHT_INFO].matched_frames == 8
    assert t.coverage[Role.JUNCTIONS].matched_frames == 8
    assert not t.junctions_approximated
    assert t.junctions.junction_id.tolist() == [3]
    assert t.junctions.polygon.iloc[0].shape == (3, 2)


def test_governing_light_and_stop_distance(tmp_path: Path) -> None:
    # light at x=40 facing +x; trigger volume centred 8 m behind it, 10 m long: x in [27, 37]
    light = LightSpec(5, x_m=40.0, y_m=0.0, trigger_dx_m=-8.0, trigger_length_m=10.0)
    spec = BagSpec(frames=100, ego_path=straight_path(5.0), lights=(light,))
    t = read_log(write_bag(tmp_path / "gov", spec, "mcap"), DEFAULT_TOPICS)
    assert t.lights.trigger_x_m.iloc[0] == pytest.approx(32.0)
    x = t.ego.x_m.to_numpy()
    gov = t.governing
    inside = (x >= 27.0) & (x <= 37.0)
    assert (gov.light_id.to_numpy() == np.where(inside, 5, 0)).all()
    dist = gov.stop_dist_m.to_numpy()
    assert np.allclose(dist[inside], 37.0 - x[inside])
    assert np.isnan(dist[~inside]).all()


def test_trigger_volume_rotates_with_the_light(tmp_path: Path) -> None:
    # light facing north (+y): a trigger offset of -8 m along its x lies 8 m south of it
    light = LightSpec(2, x_m=0.0, y_m=40.0, yaw_rad=math.pi / 2, trigger_dx_m=-8.0)
    spec = BagSpec(frames=100, ego_path=straight_path(5.0, math.pi / 2), lights=(light,))
    t = read_log(write_bag(tmp_path / "rot", spec, "ros1"), DEFAULT_TOPICS)
    row = t.lights.iloc[0]
    assert (row.trigger_x_m, row.trigger_y_m) == pytest.approx((0.0, 32.0), abs=1e-9)
    hit = t.governing[t.governing.light_id == 2]
    assert len(hit) > 0
    y = t.ego.y_m.to_numpy()[hit.frame.to_numpy()]
    assert np.allclose(hit.stop_dist_m.to_numpy(), 37.0 - y)


def test_remapped_ego_topic(tmp_path: Path) -> None:
    topics = {**DEFAULT_TOPICS, Role.EGO_ODOMETRY: "/odom"}
    path = write_bag(tmp_path / "remap", BagSpec(frames=5, topics=topics), "rosbag2")
    with pytest.raises(IngestError) as err:
        read_log(path, DEFAULT_TOPICS)
    text = str(err.value)
    assert "required role ego_odometry" in text and "/carla/ego_vehicle/odometry" in text
    assert "/odom [nav_msgs/msg/Odometry]" in text and "--topic ego_odometry=NAME" in text
    assert str(path) in text and "\n" not in text
    assert read_log(path, topics).n_frames == 5


def test_wrong_type_on_a_role_costs_that_role(tmp_path: Path) -> None:
    # the label topic remapped onto the odometry topic: wrong type, only that role is lost
    path = write_bag(tmp_path / "wrong", BagSpec(frames=4), "ros1")
    topics = {**DEFAULT_TOPICS, Role.LABEL_LIGHT: DEFAULT_TOPICS[Role.EGO_ODOMETRY]}
    t = read_log(path, topics)
    cov = t.coverage[Role.LABEL_LIGHT]
    assert (
        cov.present and not cov.usable and "expected audit_msgs/msg/TrafficLightClaim" in cov.error
    )
    assert t.light_claims == {}
    assert any("label_traffic_light" in w for w in t.warnings)


def test_progress_reaches_total(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "p", BagSpec(frames=600), "ros1")
    calls: list[tuple[int, int]] = []
    read_log(path, DEFAULT_TOPICS, progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1][0] == calls[-1][1] >= 600


def test_non_finite_poses_are_dropped_with_a_warning(tmp_path: Path) -> None:
    """A damaged message can decode to NaN or infinity; such rows are dropped (and said), so
    no distance downstream is poisoned (the clustering refused them with a traceback)."""
    from audit.cli import main

    objects = (
        ObjectSpec(track_id=100, x0_m=10.0, y0_m=3.5, vx_mps=8.0),
        ObjectSpec(track_id=200, x0_m=float("nan"), y0_m=float("inf"), vx_mps=float("nan")),
    )
    spec = BagSpec(
        frames=30,
        objects=objects,
        lights=(LightSpec(light_id=1, x_m=50.0, y_m=0.0),),
        light_claims={"/labels/traffic_light": [(True, 1, 2)] * 30},
    )
    path = write_bag(tmp_path / "nan", spec, "ros1")
    t = read_log(path, DEFAULT_TOPICS)
    assert set(t.objects["track_id"]) == {100}
    assert np.isfinite(t.objects[["x_m", "y_m", "yaw_rad", "speed_mps"]].to_numpy()).all()
    notes = [w for w in t.warnings if "non-finite" in w]
    assert len(notes) == 1 and str(path) in notes[0] and "30 object rows" in notes[0]
    assert main([str(path), "--out", str(tmp_path / "out"), "--quiet"]) in (0, 1)


def test_an_ego_message_with_a_non_finite_pose_is_dropped(tmp_path: Path) -> None:
    good = straight_path(8.0)

    def pose(i: int) -> tuple[float, float, float, float]:
        return (float("nan"), 0.0, 0.0, 8.0) if i in (3, 4) else good(i)

    path = write_bag(tmp_path / "ego", BagSpec(frames=20, ego_path=pose), "ros1")
    t = read_log(path, DEFAULT_TOPICS)
    assert t.n_frames == 18 and np.isfinite(t.ego["x_m"].to_numpy()).all()
    assert [w for w in t.warnings if "2 messages with a non-finite pose" in w]
