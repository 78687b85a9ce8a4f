"""A world that varies: each world axis of `audit simulate` changes what it should."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_sim_contract import _in_trigger, _read  # tests/ is on sys.path (rootdir)

from audit.cli import main
from audit.errors import SimulationError
from audit.ingest.tables import DEFAULT_TOPICS, Role
from audit.sim import SimConfig, TrackerNoise, simulate
from audit.sim.config import tracker_noise_from_text
from audit.sim.fleet import draw_fleet, write_types
from audit.sim.tracker import FALSE_ID_BASE, SWITCHED_ID_BASE
from audit.sim.variety import WORLD_AXES, randomized, world_path

T = DEFAULT_TOPICS
Msgs = dict[str, list[tuple[int, Any]]]


def _sim(tmp: Path, name: str, **kw: Any) -> tuple[Msgs, list[Path]]:
    pytest.importorskip("libsumo")
    base: dict[str, Any] = {
        "vehicles": 30,
        "duration_s": 12.0,
        "seed": 5,
        "warmup_s": 3.0,
        "camera": False,
    }
    paths = simulate(SimConfig(out=tmp / f"{name}.bag", **{**base, **kw}))
    return _read(paths[0]), paths


@pytest.fixture(scope="module")
def tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("world")


def _lights(msgs: Msgs) -> dict[int, Any]:
    info = msgs[T[Role.LIGHT_INFO]][0][1]
    return {li.id: li for li in info.traffic_lights}


def _claims_outside_volume(msgs: Msgs) -> tuple[int, int]:
    """(frames the label claims a light, of those with the ego outside its volume)."""
    lights = _lights(msgs)
    claimed = outside = 0
    for (_, odo), (_, claim) in zip(msgs[T[Role.EGO_ODOMETRY]], msgs[T[Role.LABEL_LIGHT]]):
        if claim.has_light:
            claimed += 1
            p = odo.pose.pose.position
            outside += not _in_trigger(lights[claim.light_id], p.x, p.y)
    return claimed, outside


def test_default_head_and_volume_unchanged(tmp: Path) -> None:
    msgs, paths = _sim(tmp, "box")
    for li in _lights(msgs).values():
        box = li.trigger_volume
        assert box.center.x - box.size.x / 2 == pytest.approx(14.0, abs=1e-6)
        assert box.size.x == pytest.approx(30.0)
    claimed, outside = _claims_outside_volume(msgs)
    assert claimed > 0 and outside == 0
    record = json.loads(world_path(paths[0]).read_text(encoding="utf-8"))
    assert record["light_layout"] == "lane_box" and record["claim_rule"] == "inside_trigger_volume"


def test_carla_layout_thin_volume_head_past_the_line(tmp: Path) -> None:
    msgs, _ = _sim(tmp, "carla", light_layout="carla")
    for li in _lights(msgs).values():
        box = li.trigger_volume
        assert 2.0 <= box.size.x <= 4.0  # thin, along the lane
        assert box.size.y >= 2 * 3.0  # across both approach lanes
        # in the light's frame (facing the traffic) the box lies ahead of the head: the head
        # stands 1-3 m past the far edge of the box (the stop line), right of the road
        past = box.center.x - box.size.x / 2
        assert 1.0 <= past <= 3.0
        assert abs(box.center.y) > box.size.y / 2
    claimed, outside = _claims_outside_volume(msgs)
    assert claimed > 0 and outside > claimed / 2  # claims reach 60 m, far beyond the volume


def test_none_layout_zero_volumes_claims_by_range(tmp: Path) -> None:
    msgs, _ = _sim(tmp, "none", light_layout="none", claim_range_m=40.0)
    lights = _lights(msgs)
    assert lights
    for li in lights.values():
        s = li.trigger_volume.size
        assert (s.x, s.y, s.z) == (0.0, 0.0, 0.0)
    assert msgs[T[Role.JUNCTIONS]][0][1].junctions
    truth = [c for _, c in msgs[T[Role.TRUTH_LIGHT]] if c.has_light]
    assert truth and all(c.light_id in lights for c in truth)


def test_tracker_noise_only_on_the_evidence_topic(tmp: Path) -> None:
    noise = TrackerNoise(
        pos_std_m=0.3,
        heading_std_deg=3.0,
        speed_std_mps=0.3,
        drop_prob=0.05,
        false_track_rate_hz=2.0,
        false_track_frames=4,
        id_switch_prob=0.01,
        latency_frames=1,
    )
    msgs, _ = _sim(tmp, "tracker", tracker_noise=noise)
    seen = [a.objects for _, a in msgs[T[Role.OBJECTS]]]
    truth = [a.objects for _, a in msgs[T[Role.TRUTH_OBJECTS]]]
    labels = [a.objects for _, a in msgs[T[Role.LABEL_OBJECTS]]]
    assert [[o.id for o in f] for f in labels] == [[o.id for o in f] for f in truth]
    dx: list[float] = []
    n_true = n_seen = 0
    false_life: dict[int, int] = {}
    switched = set()
    for k in range(1, len(seen)):
        past = {o.id: o for o in truth[k - 1]}  # one frame of latency
        n_true += len(past)
        for o in seen[k]:
            if o.id >= FALSE_ID_BASE:
                false_life[o.id] = false_life.get(o.id, 0) + 1
                assert o.classification == 6
            elif o.id >= SWITCHED_ID_BASE:
                switched.add(o.id)
            elif o.id in past:
                n_seen += 1
                dx.append(o.pose.position.x - past[o.id].pose.position.x)
    assert 0.2 < float(np.std(dx)) < 0.4
    assert n_seen < 0.98 * n_true  # some detections dropped (or renamed)
    assert false_life and all(2 <= n <= 4 for n in false_life.values())
    assert switched


def test_tracker_presets_and_overrides() -> None:
    assert tracker_noise_from_text("clean") == TrackerNoise()
    noisy = tracker_noise_from_text("tracker,pos_std_m=0.5,latency_frames=2")
    assert noisy.pos_std_m == 0.5 and noisy.latency_frames == 2 and noisy.drop_prob > 0
    with pytest.raises(SimulationError, match="tracker_noise"):
        tracker_noise_from_text("tracker,blur=1")


def test_twenty_hertz(tmp: Path) -> None:
    msgs, paths = _sim(tmp, "fast", step_s=0.05, flip_rate_per_min=10.0)
    stamps = np.array([t for t, _ in msgs[T[Role.EGO_ODOMETRY]]])
    assert set(np.diff(stamps).tolist()) == {50_000_000}
    assert len(stamps) == 240
    manifest = paths[-3].read_text(encoding="utf-8").splitlines()[1:]
    for row in manifest:
        first, last = (int(v) for v in row.split(",")[4:6])
        assert 0 <= first <= last < len(stamps) and last - first + 1 >= 20  # >= 1 s


def test_vehicle_mix_sizes(tmp: Path) -> None:
    msgs, paths = _sim(tmp, "mix", vehicles=60, vehicle_mix="varied", driver_model="mixed")
    sizes = {
        (o.id, o.classification, o.shape.dimensions[0])
        for _, arr in msgs[T[Role.TRUTH_OBJECTS]]
        for o in arr.objects
    }
    assert sizes
    for _, cls, length in sizes:
        assert 3.5 <= length <= 15.0
        assert (cls == 6 and length <= 6.5) or (cls == 7 and length >= 7.0)
    assert {cls for _, cls, _ in sizes} == {6, 7}
    record = json.loads(world_path(paths[0]).read_text(encoding="utf-8"))
    assert set(record["fleet"]) <= {"car", "van", "truck", "bus"}
    assert record["driver_ranges"]["decel"] == [2.5, 7.5]


def test_driver_types_file(tmp_path: Path) -> None:
    cfg = SimConfig(vehicles=20, driver_model="mixed", ego_style="assertive", seed=3)
    fleet = draw_fleet(cfg)
    root = ET.parse(write_types(tmp_path / "t.xml", cfg, fleet)).getroot()
    types = {el.get("id"): el.attrib for el in root.iter("vType")}
    assert len(types) == 21 and types["ego"]["jmDriveAfterRedTime"] == "0.5"
    models = {types[s.type_id]["carFollowModel"] for s in fleet}
    assert models == {"IDM", "Krauss"}
    for s in fleet:
        a = types[s.type_id]
        assert 2.5 <= float(a["decel"]) <= 7.5 and float(a["lcKeepRight"]) > 0


def test_ego_style_changes_the_drive(tmp: Path) -> None:
    def top_speed(style: str) -> float:
        msgs, _ = _sim(tmp, f"ego_{style}", vehicles=0, ego_style=style, duration_s=10.0)
        odometry = msgs[T[Role.EGO_ODOMETRY]][:50]  # the first 5 s
        return max(math.hypot(o.twist.twist.linear.x, o.twist.twist.linear.y) for _, o in odometry)

    assert top_speed("assertive") > top_speed("cautious") + 1.0


def test_light_program(tmp: Path) -> None:
    msgs, _ = _sim(tmp, "program", light_cycle_s=30.0, yellow_s=2.0, duration_s=40.0)
    timeline: dict[int, list[tuple[int, int]]] = {}
    for t, status in msgs[T[Role.LIGHT_STATUS]]:
        for light in status.traffic_lights:
            seq = timeline.setdefault(light.id, [])
            if not seq or seq[-1][1] != light.state:
                seq.append((t, light.state))
    yellows, cycles = [], []
    for seq in timeline.values():
        for (t0, s0), (t1, _s1) in itertools.pairwise(seq[1:]):  # the first stretch is an offset
            if s0 == 1:
                yellows.append((t1 - t0) / 1e9)
        reds = [t for t, s in seq[1:] if s == 0]
        cycles += [(b - a) / 1e9 for a, b in itertools.pairwise(reds)]
    assert yellows and all(abs(y - 2.0) < 0.15 for y in yellows)
    assert cycles and all(abs(c - 30.0) < 0.15 for c in cycles)


def test_randomize_records_every_axis(tmp: Path) -> None:
    cfg = SimConfig(randomize=True, seed=11)
    a, b = randomized(cfg), randomized(dataclasses.replace(cfg, seed=12))
    assert a == randomized(cfg) and a != b
    _, p1 = _sim(tmp, "r1", randomize=True, seed=11, duration_s=8.0)
    _, p2 = _sim(tmp, "r2", randomize=True, seed=11, duration_s=8.0)
    _, p3 = _sim(tmp, "r3", randomize=True, seed=12, duration_s=8.0)
    w1, w2, w3 = (world_path(p[0]).read_text(encoding="utf-8") for p in (p1, p2, p3))
    assert w1 == w2 and w1 != w3
    record = json.loads(w1)
    assert record["randomize"] is True
    assert set(WORLD_AXES) <= set(record)
    assert set(record["tracker_noise"]) == {f.name for f in dataclasses.fields(TrackerNoise)}
    assert list(record) == sorted(record)
    assert p1[0].read_bytes() == p2[0].read_bytes()


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("light_layout", "pole"),
        ("trigger_length_m", 80.0),
        ("claim_range_m", 1.0),
        ("vehicle_mix", "car=0.5,tank=0.5"),
        ("driver_model", "wiedemann"),
        ("ego_style", "reckless"),
        ("light_cycle_s", 5.0),
        ("step_s", 0.2),
    ],
)
def test_bad_world_values_name_the_key(key: str, value: object, tmp_path: Path) -> None:
    cfg = SimConfig(out=tmp_path / "x.bag", **{key: value})  # type: ignore[arg-type]
    with pytest.raises(SimulationError, match=key):
        simulate(cfg)


def test_cli_bad_rate_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["simulate", "--rate-hz", "15", "--out", str(tmp_path / "x.bag"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "rate" in err[0]
    rc = main(["simulate", "--tracker-noise", "perfect", "--out", str(tmp_path / "x.bag")])
    assert rc == 2 and "tracker_noise" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_cli_world_options(tmp_path: Path) -> None:
    pytest.importorskip("libsumo")
    out = tmp_path / "c.bag"
    argv = ["simulate", "--vehicles", "10", "--duration", "6", "--no-camera", "--quiet"]
    argv += ["--light-layout", "carla", "--trigger-depth", "2.5", "--claim-range", "50"]
    argv += ["--vehicle-mix", "varied", "--driver-model", "idm", "--ego-style", "cautious"]
    argv += ["--tracker-noise", "tracker", "--rate-hz", "20", "--out", str(out)]
    assert main(argv) == 0
    record = json.loads(world_path(out).read_text(encoding="utf-8"))
    assert record["trigger_length_m"] == 2.5 and record["claim_range_m"] == 50.0
    assert record["rate_hz"] == 20 and record["tracker_noise"]["pos_std_m"] == 0.3
    assert not math.isnan(record["step_s"])


def test_obstacle_flow_adds_traffic_on_the_obstacle_road_only_when_asked(tmp: Path) -> None:
    pytest.importorskip("libsumo")
    from audit.sim.network import build_network
    from audit.sim.world import run_world

    def flow_ids(rate: float) -> set[str]:
        cfg = SimConfig(
            scenario="obstacle",
            vehicles=10,
            duration_s=15.0,
            warmup_s=5.0,
            seed=3,
            camera=False,
            obstacle_flow_per_min=rate,
        ).validated()
        work = tmp / f"flow_{rate:g}"
        work.mkdir()
        trace = run_world(cfg, build_network(cfg, work), None, work)
        ob = trace.obstacle
        assert ob is not None
        seen = {o.sumo_id for f in trace.frames for o in f.objects if o.sumo_id.startswith("f")}
        # every one of them entered at the obstacle road's start, so it is seen on that road
        roads = {o.road for f in trace.frames for o in f.objects if o.sumo_id in seen}
        assert not seen or ob.edge_id in roads
        return seen

    assert flow_ids(0.0) == set()
    assert len(flow_ids(60.0)) >= 5  # 20 entered over 20 s; those near the ego are published
    with pytest.raises(SimulationError, match="obstacle_flow_per_min"):
        SimConfig(obstacle_flow_per_min=500.0).validated()
