"""`simulate(cfg)`: network -> SUMO run -> injected label errors -> bag(s) + manifest + truth."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from audit.errors import SimulationError
from audit.ingest.tables import DEFAULT_TOPICS, Role
from audit.ingest.write import (
    BagWriter,
    CompressedImageRecord,
    JunctionInfo,
    JunctionsRecord,
    Kind,
    LightClaimRecord,
    LightInfo,
    LightInfoRecord,
    LightStatusRecord,
    ObjectRecord,
    ObjectsRecord,
    OdometryRecord,
    VehicleInfoRecord,
)
from audit.sim.config import Scenario, SimConfig, manifest_path
from audit.sim.inject import Labels, inject, write_manifest
from audit.sim.network import Junction, build_network, read_junctions
from audit.sim.render import Renderer
from audit.sim.surround import (
    RoadRaster,
    add_surround_topics,
    read_road_raster,
    render_surround,
    write_surround_frame,
)
from audit.sim.tracker import tracker_objects
from audit.sim.truth import behaviours_path, truth_events, write_behaviours
from audit.sim.variety import randomized, world_path, write_world
from audit.sim.world import EGO_ID, UNKNOWN, Frame, SimObject, Trace, run_world

Progress = Callable[[str], None]

T = DEFAULT_TOPICS
# (role, kind, latched): every topic the simulator writes, in the contract's default names
TOPICS: tuple[tuple[Role, Kind, bool], ...] = (
    (Role.EGO_ODOMETRY, Kind.ODOMETRY, False),
    (Role.EGO_INFO, Kind.VEHICLE_INFO, True),
    (Role.OBJECTS, Kind.OBJECTS, False),
    (Role.CAMERA_COMPRESSED, Kind.COMPRESSED_IMAGE, False),
    (Role.LIGHT_INFO, Kind.LIGHT_INFO, True),
    (Role.LIGHT_STATUS, Kind.LIGHT_STATUS, False),
    (Role.JUNCTIONS, Kind.JUNCTIONS, True),
    (Role.LABEL_LIGHT, Kind.LIGHT_CLAIM, False),
    (Role.LABEL_OBJECTS, Kind.OBJECTS, False),
    (Role.TRUTH_LIGHT, Kind.LIGHT_CLAIM, False),
    (Role.TRUTH_OBJECTS, Kind.OBJECTS, False),
)


def simulate(cfg: SimConfig, progress: Progress | None = None) -> list[Path]:
    """Run one scenario; write its bag(s), manifest, behaviour truth and world record;
    returns the paths in that order."""
    cfg = randomized(cfg.validated()).validated()
    say = progress or (lambda _msg: None)
    targets = cfg.out_paths()
    _check_writable(targets[0].parent)
    with tempfile.TemporaryDirectory(prefix="audit-sim-") as tmp:
        say(f"network: {cfg.network} ({cfg.scenario})")
        net = build_network(cfg, Path(tmp))
        junctions = read_junctions(net)
        trace = run_world(cfg, net, say, Path(tmp))
        road = read_road_raster(net) if cfg.surround else None
    labels = inject(trace, cfg)
    images = _render_all(cfg, trace, say) if cfg.camera else []
    surround = _render_surround(cfg, trace, road, say) if road is not None else None
    written: list[Path] = []
    for path in targets:
        say(f"writing {path}")
        _write_bag(path, cfg, trace, labels, junctions, images, surround)
        written.append(path)
    written.append(write_manifest(manifest_path(targets[0]), trace, labels))
    written.append(write_behaviours(behaviours_path(targets[0]), truth_events(trace)))
    written.append(write_world(world_path(targets[0]), cfg, trace.fleet))
    say(f"done: {len(trace.frames)} frames, {len(labels.injections)} injected errors")
    return written


def _check_writable(folder: Path) -> None:
    if not folder.is_dir():
        raise SimulationError(f"output folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise SimulationError(f"output folder {folder} is not writable")


def _render_all(cfg: SimConfig, trace: Trace, say: Progress) -> list[bytes]:
    say("rendering camera")
    r = Renderer(cfg.image_width, cfg.image_height, cfg.weather, cfg.seed, cfg.jpeg_quality)
    r.set_lights(trace.lights)
    lanes = 3 if cfg.scenario == Scenario.OBSTACLE else 2  # as netgenerate_args
    return [r.render(k, f, lanes) for k, f in enumerate(trace.frames)]


def _render_surround(
    cfg: SimConfig, trace: Trace, road: RoadRaster, say: Progress
) -> tuple[list[list[bytes]], list[bytes]]:
    say("rendering the six surround cameras and the bird's-eye truth")
    return render_surround(road, trace.frames, cfg.seed, cfg.jpeg_quality)


def _write_bag(
    path: Path,
    cfg: SimConfig,
    trace: Trace,
    labels: Labels,
    junctions: list[Junction],
    images: list[bytes],
    surround: tuple[list[list[bytes]], list[bytes]] | None = None,
) -> None:
    with BagWriter(path, compress=cfg.compress) as w:
        for role, kind, latched in TOPICS:
            if role is Role.CAMERA_COMPRESSED and not images:
                continue
            w.add_topic(T[role], kind, latched=latched)
        if surround is not None:
            add_surround_topics(w, trace.frames[0].stamp_ns)
        t0 = trace.frames[0].stamp_ns
        w.write(T[Role.EGO_INFO], t0, VehicleInfoRecord(EGO_ID, trace.ego_type))
        w.write(T[Role.LIGHT_INFO], t0, _light_info(trace))
        w.write(T[Role.JUNCTIONS], t0, _junctions(junctions))
        last_status: tuple[tuple[int, int], ...] | None = None
        tracked = tracker_objects(trace, cfg.tracker_noise, cfg.seed)
        for k, f in enumerate(trace.frames):
            ns = f.stamp_ns
            w.write(T[Role.EGO_ODOMETRY], ns, _odometry(f))
            if f.light_states != last_status:  # sparse: published on change
                w.write(T[Role.LIGHT_STATUS], ns, LightStatusRecord(f.light_states))
                last_status = f.light_states
            every = tuple(_object(o) for o in f.objects)
            seen = every if tracked[k] is f.objects else tuple(_object(o) for o in tracked[k])
            w.write(T[Role.OBJECTS], ns, ObjectsRecord(seen))
            w.write(T[Role.TRUTH_OBJECTS], ns, ObjectsRecord(every))
            shown = every
            if labels.obstacle_hidden[k]:
                shown = tuple(r for r, o in zip(every, f.objects) if not o.injected)
            w.write(T[Role.LABEL_OBJECTS], ns, ObjectsRecord(shown))
            w.write(T[Role.TRUTH_LIGHT], ns, _claim(f, f.light_state))
            w.write(T[Role.LABEL_LIGHT], ns, _claim(f, int(labels.light_state[k])))
            if images:
                w.write(T[Role.CAMERA_COMPRESSED], ns, CompressedImageRecord(images[k]))
            if surround is not None:
                write_surround_frame(w, ns, surround[0][k], surround[1][k])


def _odometry(f: Frame) -> OdometryRecord:
    return OdometryRecord(f.ego_x_m, f.ego_y_m, f.ego_yaw_rad, f.ego_speed_mps)


def _object(o: SimObject) -> ObjectRecord:
    return ObjectRecord(
        o.id,
        o.classification,
        o.x_m,
        o.y_m,
        o.yaw_rad,
        o.speed_mps,
        o.length_m,
        o.width_m,
        o.height_m,
        z_m=o.height_m / 2.0,
    )


def _claim(f: Frame, state: int) -> LightClaimRecord:
    if not f.has_light:
        return LightClaimRecord(False, 0, UNKNOWN)
    return LightClaimRecord(True, f.light_id, state)


def _light_info(trace: Trace) -> LightInfoRecord:
    lights = tuple(
        LightInfo(
            g.id,
            g.x_m,
            g.y_m,
            g.z_m,
            g.yaw_rad,
            trigger_center=g.trigger_center_local(),
            trigger_size=(g.trigger_length_m, g.trigger_width_m, g.trigger_height_m),
        )
        for g in trace.lights
    )
    return LightInfoRecord(lights)


def _junctions(junctions: list[Junction]) -> JunctionsRecord:
    return JunctionsRecord(
        tuple(JunctionInfo(i, j.signalized, j.polygon) for i, j in enumerate(junctions, start=1))
    )
