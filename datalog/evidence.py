"""Evidence of the built-in packs: witnesses (vehicle, cluster, light ids) joined to the
signal facts that carry their distances, speeds and sizes, converted to metres and m/s.

`EVIDENCE` maps the names a pack's TOML gives (`[pack] builtin_evidence = NAME`, or
`evidence = NAME` to borrow one) to the functions."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

from datalog.pack import EvidenceFn, FactIndex, FieldRule, SubRule, Support

WitnessRow = tuple[int, str, int | str]


def _rows_at(index: FactIndex, pred: str, frame: int) -> Sequence[tuple[int | str, ...]]:
    return index.get(pred, {}).get(frame, ())


def _ints(values: Iterable[object]) -> list[int]:
    return [v for v in values if isinstance(v, int) and not isinstance(v, bool)]


def _span(values_cm: Sequence[int], scale: float = 0.01) -> dict[str, float] | None:
    if not values_cm:
        return None
    return {"min": round(min(values_cm) * scale, 2), "max": round(max(values_cm) * scale, 2)}


def _span_text(span: dict[str, float] | None) -> str:
    if span is None:
        return "?"
    lo, hi = span["min"], span["max"]
    return f"{lo:.1f}" if abs(hi - lo) < 0.05 else f"{lo:.1f} to {hi:.1f}"


def _ids_text(ids: Sequence[int | str]) -> str:
    return ", ".join(str(i) for i in ids) if ids else "?"


def _put(evidence: dict[str, object], key: str, span: dict[str, float] | None) -> None:
    if span is not None:
        evidence[f"{key}_min"] = span["min"]
        evidence[f"{key}_max"] = span["max"]


# Which sub-rules traffic_light_evidence reads what for (and so which text fields it fills for
# them): TRAFFIC_LIGHT_FIELDS below says the same for the loader, tested against the function.
def _waits(sub: str) -> bool:
    """A sub-rule whose id starts with "red": the ego waits (ego_waiting), else it proceeds."""
    return sub.startswith("red")


_LEAD_SUBS = ("red_queue", "green_with_lead")


def traffic_light_evidence(rows: Sequence[WitnessRow], index: FactIndex) -> Support:
    frames = sorted({r[0] for r in rows})
    lead_ids = sorted({w for _f, s, w in rows if s in _LEAD_SUBS}, key=str)
    cluster_ids = sorted({w for _f, s, w in rows if s == "red_cross_flow"}, key=str)
    ego_dist, ego_speed, lead_dist, lead_speed, members = [], [], [], [], []
    lights: set[int | str] = set()
    weight_per_frame: dict[int, float] = {}
    for f, sub, w in rows:
        lights.update(r[1] for r in _rows_at(index, "governed", f))
        if _waits(sub):
            ego_dist += _ints(r[1] for r in _rows_at(index, "ego_waiting", f))
        else:
            for r in _rows_at(index, "ego_proceeds", f):
                ego_dist += _ints([r[1]])
                ego_speed += _ints([r[2]])
        weight = 1.0
        if sub == "red_queue":
            lead_dist += _ints(r[2] for r in _rows_at(index, "lead_stopped", f) if r[1] == w)
        elif sub == "green_with_lead":
            lead_speed += _ints(r[2] for r in _rows_at(index, "lead_proceeds", f) if r[1] == w)
        elif sub == "red_cross_flow":
            sizes = _ints(r[2] for r in _rows_at(index, "cross_flow", f) if r[1] == w)
            members += sizes
            weight = float(max(sizes, default=1))
        weight_per_frame[f] = weight_per_frame.get(f, 0.0) + weight
    evidence: dict[str, object] = {
        "frames_with_support": len(frames),
        "sub_rules": sorted({s for _f, s, _w in rows}),
        "light_ids": sorted(lights, key=str),
        "lead_track_ids": lead_ids,
        "cross_cluster_ids": cluster_ids,
    }
    _put(evidence, "ego_dist_m", _span(ego_dist))
    _put(evidence, "ego_speed_mps", _span(ego_speed))
    _put(evidence, "lead_dist_m", _span(lead_dist))
    _put(evidence, "lead_speed_mps", _span(lead_speed))
    if members:
        evidence["cluster_members_max"] = max(members)
    text = {
        "ego_dist_m": _span_text(_span(ego_dist)),
        "ego_speed_mps": _span_text(_span(ego_speed)),
        "lead_ids": _ids_text(lead_ids),
        "lead_dist_m": _span_text(_span(lead_dist)),
        "lead_speed_mps": _span_text(_span(lead_speed)),
        "cluster_ids": _ids_text(cluster_ids),
        "cluster_members": str(max(members)) if members else "?",
        "light_ids": _ids_text(sorted(lights, key=str)),
    }
    weight = sum(weight_per_frame.values()) / max(len(weight_per_frame), 1)
    return Support(evidence, text, weight)


def obstacle_evidence(rows: Sequence[WitnessRow], index: FactIndex) -> Support:
    cluster_ids = sorted({w for _f, _s, w in rows}, key=str)
    members: list[int] = []
    behaviours: set[str] = set()
    weight_per_frame: dict[int, float] = {}
    for f, _sub, w in rows:
        facts = [r for r in _rows_at(index, "lane_change_cluster", f) if r[1] == w]
        behaviours.update(str(r[2]) for r in facts)
        sizes = _ints(r[3] for r in facts)
        members += sizes
        weight_per_frame[f] = weight_per_frame.get(f, 0.0) + float(max(sizes, default=1))
    junction = [
        d
        for c in cluster_ids
        for d in _ints(r[1] for r in index.get("cluster_junction_dist", {}).get(c, ()))
    ]
    evidence: dict[str, object] = {
        "frames_with_support": len({r[0] for r in rows}),
        "cluster_ids": cluster_ids,
        "behaviours": sorted(behaviours),
    }
    if members:
        evidence["cluster_members_max"] = max(members)
    _put(evidence, "junction_dist_m", _span(junction))
    at = _obstacle_at(rows, index)
    if at is not None:
        evidence["obstacle_x_m"], evidence["obstacle_y_m"] = at
    text = {
        "cluster_ids": _ids_text(cluster_ids),
        "cluster_members": str(max(members)) if members else "?",
        "behaviours": ", ".join(b.replace("_", " ") for b in sorted(behaviours)) or "?",
        "junction_dist_m": _span_text(_span(junction)) if junction else "more than the limit",
        "obstacle_at": f"x {at[0]:.1f} m, y {at[1]:.1f} m" if at is not None else "?",
    }
    weight = sum(weight_per_frame.values()) / max(len(weight_per_frame), 1)
    return Support(evidence, text, weight)


def _obstacle_at(rows: Sequence[WitnessRow], index: FactIndex) -> tuple[float, float] | None:
    """The estimated obstacle position (swerve_obstacle_at, metres) of the swerve that
    supports the most frames (ties: the lowest id); None where it has none."""
    frames: dict[int | str, set[int]] = {}
    for f, _s, w in rows:
        frames.setdefault(w, set()).add(f)
    for cluster in sorted(frames, key=lambda c: (-len(frames[c]), str(c))):
        for row in index.get("swerve_obstacle_at", {}).get(cluster, ()):
            xy = _ints(row[1:3])
            if len(xy) == 2:
                return round(xy[0] * 0.01, 2), round(xy[1] * 0.01, 2)
    return None


def generic_evidence(rows: Sequence[WitnessRow], index: FactIndex) -> Support:
    """For user packs without an evidence function: the witnesses themselves."""
    witnesses = sorted({w for _f, _s, w in rows}, key=str)
    per_frame: dict[int, set[int | str]] = {}
    for f, _s, w in rows:
        per_frame.setdefault(f, set()).add(w)
    weight = sum(len(v) for v in per_frame.values()) / max(len(per_frame), 1)
    evidence: dict[str, object] = {"witnesses": witnesses, "frames_with_support": len(per_frame)}
    return Support(evidence, {}, weight)


# name -> evidence function, as a pack's TOML names it
EVIDENCE: dict[str, EvidenceFn] = {
    "traffic_light": traffic_light_evidence,
    "obstacle": obstacle_evidence,
}


def _from(signal: str, *ids: str) -> Callable[[SubRule], str | None]:
    """`signal` for the sub-rules `ids` (every sub-rule without ids), else nothing."""
    return lambda sub: signal if not ids or sub.id in ids else None


# text field -> the signal an evidence function reads it from for each sub-rule: the loader
# refuses a template that uses a field for a sub-rule whose rules never use that signal (the
# finding would read "?"). Tested against the functions (tests/test_user_packs.py).
TRAFFIC_LIGHT_FIELDS: dict[str, FieldRule] = {
    "ego_dist_m": FieldRule(
        lambda s: "ego_waiting" if _waits(s.id) else "ego_proceeds",
        "from ego_waiting for sub-rule ids starting with 'red', from ego_proceeds for the others",
    ),
    "ego_speed_mps": FieldRule(
        lambda s: None if _waits(s.id) else "ego_proceeds",
        "from ego_proceeds, for sub-rule ids not starting with 'red' only",
    ),
    "lead_ids": FieldRule(
        lambda s: {"red_queue": "lead_stopped", "green_with_lead": "lead_proceeds"}.get(s.id),
        "for sub-rules red_queue (lead_stopped) and green_with_lead (lead_proceeds) only",
    ),
    "lead_dist_m": FieldRule(
        _from("lead_stopped", "red_queue"), "from lead_stopped, for sub-rule red_queue only"
    ),
    "lead_speed_mps": FieldRule(
        _from("lead_proceeds", "green_with_lead"),
        "from lead_proceeds, for sub-rule green_with_lead only",
    ),
    "cluster_ids": FieldRule(
        _from("cross_flow", "red_cross_flow"), "from cross_flow, for sub-rule red_cross_flow only"
    ),
    "cluster_members": FieldRule(
        _from("cross_flow", "red_cross_flow"), "from cross_flow, for sub-rule red_cross_flow only"
    ),
    "light_ids": FieldRule(_from("governed"), "from governed, for every sub-rule"),
}
# obstacle_evidence reads the lane-change cluster its witness names, for any sub-rule id
_CLUSTER_WITNESS = FieldRule(
    lambda s: "lane_change_cluster" if s.witness == "cluster" else None,
    'from lane_change_cluster, for sub-rules with witness = "cluster" only',
)
OBSTACLE_FIELDS: dict[str, FieldRule] = {
    name: _CLUSTER_WITNESS
    for name in ("cluster_ids", "cluster_members", "behaviours", "junction_dist_m", "obstacle_at")
}

# evidence name -> its text fields and where it reads each from
EVIDENCE_FIELDS: dict[str, dict[str, FieldRule]] = {
    "traffic_light": TRAFFIC_LIGHT_FIELDS,
    "obstacle": OBSTACLE_FIELDS,
}
