"""Run SUMO (libsumo) and record simulator truth per 10 Hz frame as plain data.

Nothing here knows about bags: `run_world` returns a `Trace`; `audit/sim/run.py` turns it
into messages. Positions are box centres in the SUMO map frame (x east, y north); SUMO's own
vehicle position is the front bumper and its angle is clockwise from north, both converted.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from audit.errors import SimulationError
from audit.sim import fleet
from audit.sim.config import LightLayout, ObstacleKind, Scenario, SimConfig
from audit.sim.fleet import CLS_CAR as CLS_CAR
from audit.sim.fleet import CLS_TRUCK as CLS_TRUCK
from audit.sim.fleet import EGO_DIMS_M as EGO_DIMS_M

START_NS = 1_700_000_000 * 10**9  # fixed log epoch: no wall clock in the data
EGO_INSERT_TRIES = 5  # candidate routes tried when the ego cannot be inserted
EGO_ID = 1  # vehicle_info id; the ego is not in the object lists
FIRST_OBJECT_ID = 1000

# derived_object_msgs classification codes (CLS_CAR, CLS_TRUCK from fleet)
CLS_UNKNOWN_SMALL = 1

# TrafficLightClaim / CarlaTrafficLightStatus state codes
RED, YELLOW, GREEN, OFF, UNKNOWN = 0, 1, 2, 3, 4

# (type id, classification, length, width, height, share of background traffic)
VEHICLE_TYPES: tuple[tuple[str, int, float, float, float, float], ...] = (
    ("car", CLS_CAR, 4.5, 1.8, 1.5, 0.85),
    ("truck", CLS_TRUCK, 8.0, 2.4, 3.2, 0.15),
)
FAR_SIDE_M = 14.0  # lane_box: light heads stand this far past the stop line (across the junction)
OBSTACLE_DIMS_M = {ObstacleKind.VEHICLE: (4.5, 1.8, 1.5), ObstacleKind.ANIMAL: (1.2, 0.5, 0.9)}


def sumo_state_code(ch: str) -> int:
    """One char of a SUMO signal state string -> TrafficLightClaim state code."""
    if ch in "Gg":
        return GREEN
    if ch in "yY":
        return YELLOW
    if ch in "rRus":  # 'u' (red+yellow) and 's' (stop sign) still mean: stop
        return RED
    if ch in "oO":
        return OFF
    return UNKNOWN


@dataclass(frozen=True)
class LightGroup:
    """One light head: the signals of one SUMO traffic light for one incoming edge."""

    id: int
    tls_id: str
    edge_id: str
    link_index: int  # the straight-most link from this edge: its state is the light's state
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float  # faces the approaching traffic
    stop_x_m: float  # stop line centre (end of the approach, across all lanes)
    stop_y_m: float
    lane_yaw_rad: float  # driving direction at the stop line
    trigger_length_m: float
    trigger_width_m: float
    trigger_height_m: float = 3.0

    def trigger_center_map(self) -> tuple[float, float]:
        half = self.trigger_length_m / 2.0
        return (
            self.stop_x_m - half * math.cos(self.lane_yaw_rad),
            self.stop_y_m - half * math.sin(self.lane_yaw_rad),
        )

    def trigger_center_local(self) -> tuple[float, float, float]:
        """Trigger-volume centre in the light's own frame (CARLA convention)."""
        cx, cy = self.trigger_center_map()
        dx, dy = cx - self.x_m, cy - self.y_m
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return (c * dx + s * dy, -s * dx + c * dy, 1.5 - self.z_m)

    def contains(self, x_m: float, y_m: float) -> bool:
        """Whether a map point lies in the trigger volume (a box aligned with the lane)."""
        cx, cy = self.trigger_center_map()
        c, s = math.cos(self.lane_yaw_rad), math.sin(self.lane_yaw_rad)
        dx, dy = x_m - cx, y_m - cy
        along, across = c * dx + s * dy, -s * dx + c * dy
        if self.trigger_length_m <= 0 or self.trigger_width_m <= 0:
            return False  # the none layout: a zero-size volume holds nothing
        return abs(along) <= self.trigger_length_m / 2 and abs(across) <= self.trigger_width_m / 2


@dataclass(frozen=True)
class SimObject:
    id: int
    sumo_id: str
    classification: int
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    length_m: float
    width_m: float
    height_m: float
    road: str
    lane: int
    injected: bool = False  # the scenario's obstacle


@dataclass(frozen=True)
class Frame:
    stamp_ns: int
    ego_x_m: float
    ego_y_m: float
    ego_yaw_rad: float
    ego_speed_mps: float
    ego_road: str
    objects: tuple[SimObject, ...]  # within range of the ego, ego excluded
    has_light: bool
    light_id: int
    light_state: int
    stop_dist_m: float  # front bumper to the governing stop line; NaN without a light
    view_light: tuple[int, int, float] | None  # next light ahead (id, state, dist) for the camera
    light_states: tuple[tuple[int, int], ...]  # every light's state
    ego_lane: int = 0  # SUMO lane index of the ego (0 rightmost), for behaviour ground truth


@dataclass(frozen=True)
class Obstacle:
    id: int
    kind: ObstacleKind
    edge_id: str
    lane: int
    x_m: float
    y_m: float
    dist_to_junction_m: float


@dataclass
class Trace:
    frames: list[Frame]
    lights: list[LightGroup]
    obstacle: Obstacle | None
    # (frame, sumo id, from lane, to lane) of vehicles on the obstacle's edge upstream of it
    lane_changes: list[tuple[int, str, int, int]] = field(default_factory=list)
    ego_type: str = "vehicle.sumo.passenger"
    # internal (junction) lane id -> SUMO link direction ('s', 'l', 'L', 'r', 'R', 't', ...)
    link_directions: dict[str, str] = field(default_factory=dict)
    step_s: float = 0.1  # seconds per frame
    fleet: list[fleet.VehicleSpec] = field(default_factory=list)  # empty: the default fleet


def _libsumo() -> Any:
    try:
        import libsumo
    except ImportError as err:
        raise SimulationError(
            "SUMO is not installed: install the sim extra: pip install 'commonsense-audit[sim]'"
        ) from err
    return libsumo


def _yaw_from_sumo(angle_deg: float) -> float:
    return math.atan2(math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg)))


class _World:
    """One libsumo session; libsumo is a process-wide singleton, so one at a time."""

    def __init__(
        self,
        cfg: SimConfig,
        net: Path,
        progress: Callable[[str], None] | None,
        workdir: Path,
    ) -> None:
        self.cfg = cfg
        self.net = net
        self.workdir = workdir
        self.custom_types = not fleet.is_default(cfg)  # vTypes from an additional file
        self.fleet = fleet.draw_fleet(cfg) if self.custom_types else []
        self.type_dims: dict[str, tuple[int, float, float, float]] = {
            s.type_id: (s.classification, s.length_m, s.width_m, s.height_m) for s in self.fleet
        }
        self.rng = np.random.default_rng(cfg.seed)
        self.ts = _libsumo()
        self.progress = progress
        self.ids: dict[str, int] = {}
        self.dims: dict[str, tuple[int, float, float, float]] = {}
        self.obstacle: Obstacle | None = None
        self.lights: list[LightGroup] = []
        self.light_of_link: dict[tuple[str, int], LightGroup] = {}
        self.lane_changes: list[tuple[int, str, int, int]] = []
        self._last_lane: dict[str, tuple[str, int]] = {}
        self.link_directions: dict[str, str] = {}

    # ---- setup ----
    def start(self) -> None:
        args = [
            "sumo",
            "-n",
            str(self.net),
            "--step-length",
            str(self.cfg.step_s),
            "--seed",
            str(self.cfg.seed),
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--time-to-teleport",
            "-1",
            "--collision.action",
            "none",
            "--default.speeddev",
            "0.1",
        ]
        if self.custom_types:
            types = fleet.write_types(self.workdir / "types.add.xml", self.cfg, self.fleet)
            args += ["-a", str(types)]
        try:
            self.ts.start(args)
        except Exception as err:  # libsumo raises its own TraCIException / FatalTraCIError
            raise SimulationError(f"{self.net}: SUMO failed to start ({err})") from err
        self.edges = sorted(e for e in self.ts.edge.getIDList() if not e.startswith(":"))
        self.edge_len = {e: self.ts.lane.getLength(f"{e}_0") for e in self.edges}
        self._define_types()
        self._build_lights()
        self.link_directions = self._link_directions()

    def _define_types(self) -> None:
        vt = self.ts.vehicletype
        for tid, _cls, length, width, height, _share in () if self.custom_types else VEHICLE_TYPES:
            vt.copy("DEFAULT_VEHTYPE", tid)
            vt.setLength(tid, length)
            vt.setWidth(tid, width)
            vt.setHeight(tid, height)
            if tid == "truck":
                vt.setMaxSpeed(tid, 25.0)
        if not self.custom_types:  # otherwise the ego's type comes from the additional file
            vt.copy("DEFAULT_VEHTYPE", "ego")
            vt.setLength("ego", EGO_DIMS_M[0])
            vt.setWidth("ego", EGO_DIMS_M[1])
        for kind, (length, width, height) in OBSTACLE_DIMS_M.items():
            tid = f"obstacle_{kind.value}"
            vt.copy("DEFAULT_VEHTYPE", tid)
            vt.setLength(tid, length)
            vt.setWidth(tid, width)
            vt.setHeight(tid, height)
            vt.setMinGap(tid, 0.5)

    def _build_lights(self) -> None:
        """One light per (traffic light, incoming edge), ids 1.. in sorted order."""
        tl = self.ts.trafficlight
        groups: dict[tuple[str, str], list[tuple[int, str, str]]] = {}
        for tls in sorted(tl.getIDList()):
            self._set_program(tls)
            for index, links in enumerate(tl.getControlledLinks(tls)):
                for in_lane, out_lane, _via in links:
                    edge = self.ts.lane.getEdgeID(in_lane)
                    groups.setdefault((tls, edge), []).append((index, in_lane, out_lane))
            # random phase offsets: real towns are not all in step
            n_phases = len(tl.getAllProgramLogics(tls)[0].phases)
            tl.setPhase(tls, int(self.rng.integers(n_phases)))
            tl.setPhaseDuration(tls, float(self.rng.uniform(2.0, 20.0)))
        for light_id, ((tls, edge), links) in enumerate(sorted(groups.items()), start=1):
            group = self._light_group(light_id, tls, edge, links)
            self.lights.append(group)
            for index, _in, _out in links:
                self.light_of_link[(tls, index)] = group

    def _set_program(self, tls: str) -> None:
        """Rescale a light's program to `light_cycle_s` with `yellow_s` yellows (if set)."""
        cycle, yellow = self.cfg.light_cycle_s, self.cfg.yellow_s
        if cycle is None and yellow is None:
            return
        tl = self.ts.trafficlight
        logic = tl.getAllProgramLogics(tls)[0]
        phases = list(logic.phases)
        is_yellow = [("y" in p.state or "Y" in p.state) for p in phases]
        durations = [
            yellow if (yel and yellow is not None) else float(p.duration)
            for p, yel in zip(phases, is_yellow)
        ]
        if cycle is not None:
            fixed = sum(d for d, yel in zip(durations, is_yellow) if yel)
            rest = sum(d for d, yel in zip(durations, is_yellow) if not yel)
            scale = max(1.0, cycle - fixed) / rest if rest > 0 else 1.0
            durations = [d if yel else d * scale for d, yel in zip(durations, is_yellow)]
        logic.phases = [self.ts.TraCIPhase(d, p.state, d, d) for d, p in zip(durations, phases)]
        tl.setProgramLogic(tls, logic)

    def _link_directions(self) -> dict[str, str]:
        """Every internal lane -> the direction of the link it belongs to (read-only calls).

        A link's first internal lane is its `via`; a left turn waiting inside the junction
        continues on a second internal lane, which inherits the direction.
        """
        out: dict[str, str] = {}
        todo: list[tuple[str, str]] = []
        for lane in self.ts.lane.getIDList():
            if lane.startswith(":"):
                continue
            for link in self.ts.lane.getLinks(lane):
                via, direction = str(link[4]), str(link[6])
                if via:
                    todo.append((via, direction))
        while todo:
            lane, direction = todo.pop()
            if lane in out:
                continue
            out[lane] = direction
            for link in self.ts.lane.getLinks(lane):
                for nxt in (str(link[0]), str(link[4])):
                    if nxt.startswith(":") and nxt not in out:
                        todo.append((nxt, direction))
        return out

    def _light_group(
        self, light_id: int, tls: str, edge: str, links: list[tuple[int, str, str]]
    ) -> LightGroup:
        lane_ids = [f"{edge}_{i}" for i in range(self.ts.edge.getLaneNumber(edge))]
        ends = [self.ts.lane.getShape(lid) for lid in lane_ids]
        widths = [self.ts.lane.getWidth(lid) for lid in lane_ids]
        (x0, y0), (x1, y1) = ends[0][-2], ends[0][-1]
        yaw = math.atan2(y1 - y0, x1 - x0)
        stop_x = float(np.mean([s[-1][0] for s in ends]))
        stop_y = float(np.mean([s[-1][1] for s in ends]))
        width = float(sum(widths))
        # lane_box: the head stands on the far right corner of the junction, facing the
        # approach, so the camera of a car waiting at the line still sees it (lane 0 is the
        # rightmost); carla: on a pole at the near right kerb, just past the line
        right = width / 2.0 + 1.0
        past = self.cfg.head_offset_m
        lx = stop_x + right * math.sin(yaw) + past * math.cos(yaw)
        ly = stop_y - right * math.cos(yaw) + past * math.sin(yaw)
        length = min(self.cfg.trigger_depth_m, max(5.0, self.edge_len[edge] - 2.0))
        none = self.cfg.light_layout == LightLayout.NONE
        straight = min(links, key=lambda link: self._turn(link[1], link[2]))[0]
        return LightGroup(
            id=light_id,
            tls_id=tls,
            edge_id=edge,
            link_index=straight,
            x_m=lx,
            y_m=ly,
            z_m=5.0,
            yaw_rad=_wrap(yaw + math.pi),
            stop_x_m=stop_x,
            stop_y_m=stop_y,
            lane_yaw_rad=yaw,
            trigger_length_m=length,
            trigger_width_m=0.0 if none else width + 1.0,
            trigger_height_m=0.0 if none else 3.0,
        )

    def _turn(self, in_lane: str, out_lane: str) -> float:
        a = self.ts.lane.getShape(in_lane)
        b = self.ts.lane.getShape(out_lane)
        ya = math.atan2(a[-1][1] - a[-2][1], a[-1][0] - a[-2][0])
        yb = math.atan2(b[1][1] - b[0][1], b[1][0] - b[0][0])
        return abs(_wrap(yb - ya))

    # ---- routes ----
    def _route(
        self, start: str, min_len_m: float, rng: np.random.Generator | None = None
    ) -> list[str]:
        """A connected route from `start` at least `min_len_m` long (chained random trips,
        drawn from `rng`, the world's own generator by default)."""
        rng = self.rng if rng is None else rng
        route = [start]
        length = self.edge_len[start]
        for _ in range(12):
            if length >= min_len_m:
                break
            target = self.edges[int(rng.integers(len(self.edges)))]
            found = self.ts.simulation.findRoute(route[-1], target).edges
            if len(found) < 2:
                continue
            route.extend(found[1:])
            length += sum(self.edge_len[e] for e in found[1:])
        return route

    def add_background(self) -> None:
        n = self.cfg.vehicles
        if n == 0:
            return
        shares = np.array([t[5] for t in VEHICLE_TYPES])
        horizon_m = (self.cfg.warmup_s + self.cfg.duration_s) * 15.0 + 300.0
        for k in range(n):
            vid = f"v{k:04d}"
            start = self.edges[int(self.rng.integers(len(self.edges)))]
            route = self._through_obstacle(start) if k % 3 == 0 else []
            route = route or self._route(start, horizon_m)
            vtype = VEHICLE_TYPES[int(self.rng.choice(len(VEHICLE_TYPES), p=shares))][0]
            if self.fleet:  # the draw above is kept so routes match the default world's
                vtype = self.fleet[k].type_id
            self.ts.route.add(f"r_{vid}", route)
            depart = float(self.rng.uniform(0.0, 3.0))
            self.ts.vehicle.add(
                vid,
                f"r_{vid}",
                typeID=vtype,
                depart=f"{depart:.1f}",
                departPos="random",
                departLane="best",
                departSpeed="max",
            )

    def add_obstacle_flow(self) -> None:
        """`obstacle_flow_per_min` extra road users entering the obstacle's edge at its start,
        spread over the warm-up and the drive, on random lanes: the busy road a real blocked
        lane lies on. Drawn from a generator of their own, so a world without them (the
        default, 0) is the same as before the option existed."""
        rate = self.cfg.obstacle_flow_per_min
        if self.obstacle is None or rate <= 0:
            return
        rng = np.random.default_rng([self.cfg.seed, 19])
        span_s = self.cfg.warmup_s + self.cfg.duration_s
        edge = self.obstacle.edge_id
        shares = np.array([t[5] for t in VEHICLE_TYPES])
        for k in range(round(rate * span_s / 60.0)):
            vid = f"f{k:04d}"
            self.ts.route.add(f"r_{vid}", self._route(edge, 400.0, rng))
            if self.fleet:
                vtype = self.fleet[int(rng.integers(len(self.fleet)))].type_id
            else:
                vtype = VEHICLE_TYPES[int(rng.choice(len(VEHICLE_TYPES), p=shares))][0]
            self.ts.vehicle.add(
                vid,
                f"r_{vid}",
                typeID=vtype,
                depart=f"{rng.uniform(0.0, span_s):.1f}",
                departPos="base",
                departLane="random",
                departSpeed="max",
            )

    def _through_obstacle(self, start: str) -> list[str]:
        """A route via the obstacle's edge: a third of the traffic meets the blocked lane."""
        if self.obstacle is None:
            return []
        edge = self.obstacle.edge_id
        found = list(self.ts.simulation.findRoute(start, edge).edges)
        if not found:
            return []
        return found + self._route(edge, 400.0)[1:]

    def ego_routes(self) -> list[list[str]]:
        """Candidate ego routes, best first: the one crossing the most signalised approaches
        within reach, then the others drawn (distinct starts), for when the best one's first
        edge is too full to insert the ego. The draws are the same whatever is used."""
        if self.obstacle is not None:
            return [self._obstacle_ego_route()]
        controlled = {g.edge_id for g in self.lights}
        reach_m = self.cfg.duration_s * 11.0
        drawn: list[tuple[tuple[int, float], int, list[str]]] = []
        for i in range(40):
            start = self.edges[int(self.rng.integers(len(self.edges)))]
            route = self._route(start, reach_m + 200.0)
            score, run = 0, 0.0
            for e in route:
                if run > reach_m:
                    break
                score += e in controlled
                run += self.edge_len[e]
            drawn.append(((score, -abs(run - reach_m)), i, route))
        # the best key first, the earliest drawn among equals; one route per first edge (the
        # edge that was too full is the reason to try another)
        drawn.sort(key=lambda d: (-d[0][0], -d[0][1], d[1]))
        out: list[list[str]] = []
        for _, _, route in drawn:
            if route[0] not in {r[0] for r in out}:
                out.append(route)
        return out

    def _obstacle_ego_route(self) -> list[str]:
        assert self.obstacle is not None
        edge = self.obstacle.edge_id
        # start upstream: on the obstacle's edge (obstacle scenario) or one edge before (mixed)
        if self.cfg.scenario == Scenario.MIXED:
            before = [
                e
                for e in self.edges
                if self.ts.edge.getToJunction(e) == self.ts.edge.getFromJunction(edge)
                and self.ts.edge.getFromJunction(e) != self.ts.edge.getToJunction(edge)
            ]
            if before:
                prev = before[int(self.rng.integers(len(before)))]
                tail = self._route(edge, 600.0)
                return [prev, *tail]
        return self._route(edge, 800.0)

    def add_obstacle(self) -> None:
        if self.cfg.scenario == Scenario.INTERSECTION:
            return
        kind = ObstacleKind(self.cfg.obstacle)
        edge = self._obstacle_edge()
        length_m = self.edge_len[edge]
        pos = length_m / 2.0
        lane = 0  # the rightmost lane: traffic must pass on the left
        self.ts.route.add("r_obstacle", [edge])
        self.ts.vehicle.add(
            "obstacle",
            "r_obstacle",
            typeID=f"obstacle_{kind.value}",
            depart="0",
            departPos=f"{pos:.1f}",
            departLane=str(lane),
            departSpeed="0",
        )
        self.ts.vehicle.setStop("obstacle", edge, pos=pos + 0.5, laneIndex=lane, duration=1e6)
        shape = self.ts.lane.getShape(f"{edge}_{lane}")
        x, y = _point_along(shape, pos)
        self.obstacle = Obstacle(
            FIRST_OBJECT_ID - 1, kind, edge, lane, x, y, dist_to_junction_m=pos
        )

    def _obstacle_edge(self) -> str:
        """The longest multi-lane edge (mid-block is then farthest from any junction)."""
        multi = [e for e in self.edges if self.ts.edge.getLaneNumber(e) >= 2]
        pool = multi or self.edges
        longest = max(self.edge_len[e] for e in pool)
        best = sorted(str(e) for e in pool if self.edge_len[e] >= longest - 1.0)
        return best[int(self.rng.integers(len(best)))]

    def add_ego(self, route: list[str], attempt: int = 0) -> None:
        route_id = "r_ego" if attempt == 0 else f"r_ego_{attempt}"
        self.ts.route.add(route_id, route)
        pos = "base"
        if self.obstacle is not None and route[0] != self.obstacle.edge_id:
            # mixed: start shortly before the light so the ego also reaches the obstacle
            pos = f"{max(0.0, self.edge_len[route[0]] - 80.0):.1f}"
        self.ts.vehicle.add(
            "ego",
            route_id,
            typeID="ego",
            depart="now",
            departPos=pos,
            departLane="best",
            departSpeed="0",
        )
        self.ts.vehicle.setColor("ego", (255, 0, 0, 255))

    # ---- recording ----
    def _object(self, vid: str, fx: float, fy: float) -> SimObject:
        """The vehicle `vid` whose front bumper SUMO puts at (fx, fy)."""
        v = self.ts.vehicle
        if vid not in self.ids:
            self.ids[vid] = (
                self.obstacle.id
                if vid == "obstacle" and self.obstacle
                else FIRST_OBJECT_ID + len(self.ids)
            )
            self.dims[vid] = self._dims(v.getTypeID(vid))
        cls, length, width, height = self.dims[vid]
        yaw = _yaw_from_sumo(v.getAngle(vid))
        return SimObject(
            id=self.ids[vid],
            sumo_id=vid,
            classification=cls,
            x_m=fx - length / 2 * math.cos(yaw),
            y_m=fy - length / 2 * math.sin(yaw),
            yaw_rad=yaw,
            speed_mps=v.getSpeed(vid),
            length_m=length,
            width_m=width,
            height_m=height,
            road=v.getRoadID(vid),
            lane=v.getLaneIndex(vid),
            injected=vid == "obstacle",
        )

    def _dims(self, type_id: str) -> tuple[int, float, float, float]:
        if type_id in self.type_dims:
            return self.type_dims[type_id]
        for tid, cls, length, width, height, _ in VEHICLE_TYPES:
            if tid == type_id:
                return cls, length, width, height
        if type_id.startswith("obstacle_"):
            kind = ObstacleKind(type_id.removeprefix("obstacle_"))
            length, width, height = OBSTACLE_DIMS_M[kind]
            cls = CLS_CAR if kind is ObstacleKind.VEHICLE else CLS_UNKNOWN_SMALL
            return cls, length, width, height
        return CLS_CAR, 4.5, 1.8, 1.5

    def _ego_light(self, ex: float, ey: float, road: str) -> tuple[bool, int, int, float, Any]:
        nxt = self.ts.vehicle.getNextTLS("ego")
        if not nxt:
            return False, 0, UNKNOWN, math.nan, None
        tls, index, dist, state = nxt[0]
        group = self.light_of_link.get((tls, index))
        if group is None:
            return False, 0, UNKNOWN, math.nan, None
        code = sumo_state_code(state)
        view = (group.id, code, float(dist)) if dist <= 120.0 else None
        claim_range = self.cfg.claim_range
        if claim_range is None:
            governed = road == group.edge_id and group.contains(ex, ey)
        else:  # a claim by distance to the stop line along the approach
            governed = road == group.edge_id and dist <= claim_range
        if not governed:
            return False, 0, UNKNOWN, math.nan, view
        return True, group.id, code, float(dist), view

    def _light_states(self) -> tuple[tuple[int, int], ...]:
        states: dict[str, str] = {}
        out = []
        for g in self.lights:
            if g.tls_id not in states:
                states[g.tls_id] = self.ts.trafficlight.getRedYellowGreenState(g.tls_id)
            out.append((g.id, sumo_state_code(states[g.tls_id][g.link_index])))
        return tuple(out)

    def _track_lane_changes(self, frame: int) -> None:
        """Lane changes of vehicles on the obstacle's edge, upstream within 200 m."""
        ob = self.obstacle
        if ob is None:
            return
        for vid in self.ts.edge.getLastStepVehicleIDs(ob.edge_id):
            if vid == "obstacle":
                continue
            lane = self.ts.vehicle.getLaneIndex(vid)
            pos = self.ts.vehicle.getLanePosition(vid)
            prev = self._last_lane.get(vid)
            upstream = ob.dist_to_junction_m - 200.0 <= pos <= ob.dist_to_junction_m + 10.0
            if prev and prev[0] == ob.edge_id and prev[1] != lane and upstream:
                self.lane_changes.append((frame, vid, prev[1], lane))
            self._last_lane[vid] = (ob.edge_id, lane)

    def _insert_ego(self) -> None:
        """Insert the ego on the best candidate route; where its first edge stays too full for
        5 s (dense traffic), withdraw it and try the next candidate."""
        v = self.ts.vehicle
        routes = self.ego_routes()[:EGO_INSERT_TRIES]
        for attempt, route in enumerate(routes):
            self.add_ego(route, attempt)
            for _ in range(round(5.0 / self.cfg.step_s)):  # wait for the ego to be inserted
                self.ts.simulationStep()
                if "ego" in v.getIDList():
                    return
            v.remove("ego")  # still waiting to depart: withdraw it
        cfg = self.cfg
        n = len(routes)
        where = "its candidate route" if n == 1 else f"any of {n} candidate routes"
        raise SimulationError(
            f"network {cfg.network!r}, seed {cfg.seed}: the ego vehicle could not be inserted "
            f"on {where} (traffic blocks the first edge); use fewer --vehicles or another --seed"
        )

    def record(self) -> list[Frame]:
        v = self.ts.vehicle
        step = self.cfg.step_s
        for _ in range(round(self.cfg.warmup_s / step)):
            self.ts.simulationStep()
        self._insert_ego()
        frames: list[Frame] = []
        n = self.cfg.n_frames
        range2 = self.cfg.object_range_m**2
        ego_len = EGO_DIMS_M[0]
        for k in range(n):
            if k:
                self.ts.simulationStep()
            if "ego" not in v.getIDList():
                break  # the ego reached the end of its route
            fx, fy = v.getPosition("ego")
            yaw = _yaw_from_sumo(v.getAngle("ego"))
            ex, ey = fx - ego_len / 2 * math.cos(yaw), fy - ego_len / 2 * math.sin(yaw)
            road = v.getRoadID("ego")
            objects = []
            for vid in v.getIDList():
                if vid == "ego":
                    continue
                px, py = v.getPosition(vid)
                if (px - ex) ** 2 + (py - ey) ** 2 <= range2:
                    objects.append(self._object(vid, px, py))
            has, lid, state, dist, view = self._ego_light(ex, ey, road)
            self._track_lane_changes(k)
            frames.append(
                Frame(
                    stamp_ns=START_NS + round(k * step * 1e9),
                    ego_x_m=ex,
                    ego_y_m=ey,
                    ego_yaw_rad=yaw,
                    ego_speed_mps=v.getSpeed("ego"),
                    ego_road=road,
                    objects=tuple(objects),
                    has_light=has,
                    light_id=lid,
                    light_state=state,
                    stop_dist_m=dist,
                    view_light=view,
                    light_states=self._light_states(),
                    ego_lane=v.getLaneIndex("ego"),
                )
            )
            if self.progress and k % 100 == 0:
                self.progress(f"simulated {k * step:.0f}/{self.cfg.duration_s:.0f} s")
        return frames

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.ts.close()


def run_world(
    cfg: SimConfig,
    net: Path,
    progress: Callable[[str], None] | None = None,
    workdir: Path | None = None,
) -> Trace:
    """Simulate the scenario on `net` and return the recorded truth (`workdir`: where an
    additional file of vTypes may be written; a temporary folder when None)."""
    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="audit-sim-") as tmp:
            return run_world(cfg, net, progress, Path(tmp))
    world = _World(cfg, net, progress, workdir)
    try:
        world.start()
        world.add_obstacle()
        world.add_background()
        world.add_obstacle_flow()
        frames = world.record()
    except SimulationError:
        raise
    except Exception as err:  # libsumo errors carry SUMO's own message
        raise SimulationError(f"{net}: SUMO error: {err}") from err
    finally:
        world.close()
    if len(frames) < 10:
        raise SimulationError(f"{net}: the ego drove only {len(frames)} frames")
    return Trace(
        frames,
        world.lights,
        world.obstacle,
        world.lane_changes,
        link_directions=world.link_directions,
        step_s=cfg.step_s,
        fleet=world.fleet,
    )


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _point_along(shape: Any, s_m: float) -> tuple[float, float]:
    run = 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(shape):
        seg = math.hypot(x1 - x0, y1 - y0)
        if run + seg >= s_m and seg > 0:
            t = (s_m - run) / seg
            return x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        run += seg
    return float(shape[-1][0]), float(shape[-1][1])
