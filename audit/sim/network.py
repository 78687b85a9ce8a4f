"""Road networks: generated with SUMO's netgenerate, or a given `.net.xml`; junction polygons."""

from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from audit.errors import SimulationError
from audit.sim.config import NetworkKind, Scenario, SimConfig


@dataclass(frozen=True)
class Junction:
    sumo_id: str
    signalized: bool
    polygon: tuple[tuple[float, float], ...]


def sumo_binary(name: str) -> Path:
    """Path of a SUMO binary shipped in the eclipse-sumo wheel."""
    try:
        import sumo
    except ImportError as err:
        raise SimulationError(
            "SUMO is not installed: install the sim extra: pip install 'commonsense-audit[sim]'"
        ) from err
    path = Path(sumo.SUMO_HOME) / "bin" / name
    if not path.exists():
        raise SimulationError(f"SUMO binary {name} not found under {sumo.SUMO_HOME}/bin")
    return path


def _tls_args(cycle_s: int) -> list[str]:
    return ["--default-junction-type", "traffic_light", "--tls.cycle.time", str(cycle_s)]


def netgenerate_args(cfg: SimConfig) -> list[str]:
    """netgenerate options for the scenario and network kind (all signalised junctions)."""
    kind = NetworkKind(cfg.network)
    if cfg.scenario == Scenario.OBSTACLE:
        # two long parallel 3-lane roads: the obstacle sits 500 m from either junction
        return [
            "--grid",
            "--grid.x-number",
            "2",
            "--grid.y-number",
            "2",
            "--grid.x-length",
            "1000",
            "--grid.y-length",
            "150",
            "--grid.attach-length",
            "150",
            "-L",
            "3",
            *_tls_args(40),
        ]
    if cfg.scenario == Scenario.MIXED:
        return [
            "--grid",
            "--grid.x-number",
            "3",
            "--grid.y-number",
            "3",
            "--grid.x-length",
            "850",
            "--grid.y-length",
            "220",
            "--grid.attach-length",
            "120",
            "-L",
            "2",
            *_tls_args(40),
        ]
    if kind is NetworkKind.SPIDER:
        return [
            "--spider",
            "--spider.arm-number",
            "6",
            "--spider.circle-number",
            "3",
            "--spider.space-radius",
            "160",
            "--spider.attach-length",
            "120",
            "-L",
            "2",
            *_tls_args(50),
        ]
    if kind is NetworkKind.RANDOM:
        return [
            "--rand",
            "--rand.iterations",
            "80",
            "--rand.min-distance",
            "150",
            "--rand.max-distance",
            "300",
            "--rand.grid",
            "-L",
            "2",
            *_tls_args(50),
        ]
    return [
        "--grid",
        "--grid.number",
        "4",
        "--grid.length",
        "200",
        "--grid.attach-length",
        "120",
        "-L",
        "2",
        *_tls_args(50),
    ]


def build_network(cfg: SimConfig, workdir: Path) -> Path:
    """The `.net.xml` to simulate: the given file, or one generated into `workdir`."""
    if cfg.network.endswith(".net.xml"):
        return Path(cfg.network)
    out = workdir / "town.net.xml"
    cmd = [
        str(sumo_binary("netgenerate")),
        *netgenerate_args(cfg),
        "--no-turnarounds",
        "true",
        "--seed",
        str(cfg.seed),
        "--no-warnings",
        "true",
        "-o",
        str(out),
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as err:  # e.g. the binary is not executable on this platform
        raise SimulationError(f"netgenerate cannot run ({err})") from err
    if proc.returncode != 0 or not out.exists():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        raise SimulationError(f"netgenerate failed for network {cfg.network!r}: {tail[0]}")
    return out


def read_junctions(net: Path) -> list[Junction]:
    """Non-internal junctions with their SUMO shapes (map frame), sorted by id."""
    try:
        root = ET.parse(net).getroot()
    except (OSError, ET.ParseError) as err:
        raise SimulationError(f"{net}: cannot read network ({err})") from err
    out: list[Junction] = []
    for j in root.iter("junction"):
        jtype = j.get("type", "")
        if jtype == "internal":
            continue
        try:
            shape = _parse_shape(j.get("shape", ""))
        except ValueError as err:
            raise SimulationError(
                f"{net}: junction {j.get('id', '')!r}: bad shape ({err})"
            ) from err
        if len(shape) < 3:
            continue  # dead ends without area: nothing for the auditor to reason about
        out.append(Junction(j.get("id", ""), jtype.startswith("traffic_light"), shape))
    return sorted(out, key=lambda j: j.sumo_id)


def _parse_shape(text: str) -> tuple[tuple[float, float], ...]:
    points: list[tuple[float, float]] = []
    for pair in text.split():
        x, _, y = pair.partition(",")
        points.append((float(x), float(y.split(",")[0])))
    return tuple(points)
