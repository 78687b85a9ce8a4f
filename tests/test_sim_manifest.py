"""Each injected error lies inside the bag, and labels differ from truth exactly there."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

pytest.importorskip("libsumo")

from rosbags.highlevel import AnyReader

from audit.ingest.tables import DEFAULT_TOPICS, Role
from audit.sim import SimConfig, manifest_path, simulate
from audit.sim.inject import MANIFEST_COLUMNS

T = DEFAULT_TOPICS


def _messages(path: Path) -> dict[str, list[object]]:
    out: dict[str, list[object]] = {}
    with AnyReader([path]) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def _manifest(path: Path) -> list[dict[str, str]]:
    with manifest_path(path).open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return rows


def _stamp(msg: object) -> int:
    st = msg.header.stamp  # type: ignore[attr-defined]
    return int(st.sec) * 10**9 + int(st.nanosec)


def _check_inside(rows: list[dict[str, str]], odo: list[object]) -> None:
    stamps = [_stamp(m) for m in odo]
    for row in rows:
        first, last = int(row["first_frame"]), int(row["last_frame"])
        assert 0 <= first <= last < len(odo)
        assert int(row["start_ns"]) == stamps[first]
        assert int(row["end_ns"]) == stamps[last]
        assert row["evidence"] in ("true", "false")


def test_light_flips_match_label_differences(tmp_path: Path) -> None:
    cfg = SimConfig(
        scenario="intersection",
        vehicles=40,
        duration_s=30.0,
        seed=8,
        warmup_s=5.0,
        out=tmp_path / "flips.bag",
        flip_rate_per_min=8.0,
        camera=False,
    )
    bag = simulate(cfg)[0]
    msgs = _messages(bag)
    rows = _manifest(bag)
    with manifest_path(bag).open(encoding="utf-8") as fh:
        assert tuple(fh.readline().strip().split(",")) == MANIFEST_COLUMNS
    flips = [r for r in rows if r["kind"] == "traffic_light_flip"]
    assert flips, "a 30 s drive at 8 flips/min must get at least one flip"
    _check_inside(rows, msgs[T[Role.EGO_ODOMETRY]])
    labels, truth = msgs[T[Role.LABEL_LIGHT]], msgs[T[Role.TRUTH_LIGHT]]
    expected: set[int] = set()
    for r in flips:
        assert {r["true_state"], r["claimed_state"]} == {"red", "green"}
        expected |= set(range(int(r["first_frame"]), int(r["last_frame"]) + 1))
        for k in range(int(r["first_frame"]), int(r["last_frame"]) + 1):
            assert truth[k].light_id == int(r["light_id"])  # type: ignore[attr-defined]
    differ = {
        k
        for k, (a, b) in enumerate(zip(labels, truth))
        if (a.has_light, a.light_id, a.state) != (b.has_light, b.light_id, b.state)  # type: ignore[attr-defined]
    }
    assert differ == expected


def test_obstacle_missing_matches_label_differences(tmp_path: Path) -> None:
    cfg = SimConfig(
        scenario="obstacle",
        vehicles=40,
        duration_s=40.0,
        seed=9,
        warmup_s=10.0,
        out=tmp_path / "obstacle.bag",
        flip_rate_per_min=0.0,
        camera=False,
    )
    bag = simulate(cfg)[0]
    msgs = _messages(bag)
    rows = _manifest(bag)
    assert [r["kind"] for r in rows] == ["obstacle_missing"] * len(rows)
    assert rows, "the ego drives past the obstacle within 40 s"
    _check_inside(rows, msgs[T[Role.EGO_ODOMETRY]])
    track = int(rows[0]["track_id"])
    hidden: set[int] = set()
    for r in rows:
        hidden |= set(range(int(r["first_frame"]), int(r["last_frame"]) + 1))
    labels, truth = msgs[T[Role.LABEL_OBJECTS]], msgs[T[Role.TRUTH_OBJECTS]]
    evidence_objs = msgs[T[Role.OBJECTS]]
    for k, (lab, tru, ev) in enumerate(zip(labels, truth, evidence_objs)):
        lab_ids = {o.id for o in lab.objects}  # type: ignore[attr-defined]
        tru_ids = {o.id for o in tru.objects}  # type: ignore[attr-defined]
        ev_ids = {o.id for o in ev.objects}  # type: ignore[attr-defined]
        assert ev_ids == tru_ids
        if k in hidden:
            assert tru_ids - lab_ids == {track}
        else:
            assert lab_ids == tru_ids
    obstacle = [
        o
        for arr in truth
        for o in arr.objects
        if o.id == track  # type: ignore[attr-defined]
    ]
    assert obstacle and all(abs(o.twist.linear.x) + abs(o.twist.linear.y) < 0.1 for o in obstacle)
    assert obstacle[0].classification == 6  # a stopped car
