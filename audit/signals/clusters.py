"""Behaviour clusters: DBSCAN of event start locations per behaviour in a sliding window.

The paper's procedure: a `window_s` (20 s) window slides by `step_s`; inside it, for each
behaviour, DBSCAN (`eps_m` 2.7, `min_samples` 2) runs on where the events start. The same
group of vehicles is found again in every overlapping window, so clusters that share a member
event are merged into one (connected components over the events), whose frame range runs from
its first member's start to its last member's end.

The eps-neighbourhoods are computed once per behaviour (a k-d tree) and handed to DBSCAN as a
sparse precomputed distance matrix: the windows' slices of it are laid on the diagonal of one
block matrix, so one DBSCAN call clusters every window exactly as if alone. Windows with too
few events that have a neighbour, or with the same events as an earlier window, are skipped;
only the windows where the events change are visited at all (`_window_starts`), so time and
memory follow the events, not the time span of the log.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy.sparse import block_diag, coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from sklearn.cluster import DBSCAN

from audit.config import ClusterConfig
from audit.errors import ConfigError
from audit.ingest.tables import LogTables
from audit.signals.events import EVENT_COLUMNS
from audit.signals.geometry import NO_JUNCTION, box_polygon_distance_m
from audit.signals.tracks import EGO_TRACK_ID

# Column order of the clusters table (one row per merged cluster).
CLUSTER_COLUMNS: tuple[str, ...] = (
    "cluster_id",  # int64, 0.. in order of start_ns
    "behaviour",  # str, a datalog.vocab.Behaviour value shared by every member event
    "first_frame",  # int64, first frame of the earliest member event
    "last_frame",  # int64, last frame of the latest member event
    "start_ns",  # int64
    "end_ns",  # int64
    "min_x_m",  # float64: the location box of the member events' start locations
    "min_y_m",
    "max_x_m",
    "max_y_m",
    "members",  # int64, distinct vehicles (the ego counts)
    "member_ids",  # tuple[int, ...], their track ids, sorted (ego: -1)
    "event_ids",  # tuple[int, ...], the member events
    "ego_member",  # bool, an event of the ego is a member
    "junction_id",  # int64, the junction most member events traverse, else -1
    "heading_rad",  # float64, circular mean of the members' heading at their start
    "junction_dist_m",  # float64, box to the nearest junction polygon; inf without junctions
)


def empty_clusters() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=_dtype(c)) for c in CLUSTER_COLUMNS})


def build_clusters(events: pd.DataFrame, tables: LogTables, cfg: ClusterConfig) -> pd.DataFrame:
    """Merged DBSCAN clusters of the events' start locations (CLUSTER_COLUMNS)."""
    _check_config(cfg)
    missing = [c for c in EVENT_COLUMNS if c not in events.columns]
    if missing:
        # a programming error (events come from build_events), not a user's
        raise ValueError(f"{tables.path}: events table lacks columns {', '.join(missing)}")
    groups: list[np.ndarray] = []
    for _, of_behaviour in events.groupby("behaviour", sort=True):
        groups.extend(_clusters_of_behaviour(of_behaviour, cfg))
    if not groups:
        return empty_clusters()
    columns = {c: events[c].to_numpy() for c in EVENT_COLUMNS}
    rows = [_cluster_row(columns, events.index.get_indexer(idx), tables) for idx in groups]
    clusters = pd.DataFrame(rows).sort_values(["start_ns", "behaviour"], ignore_index=True)
    clusters.insert(0, "cluster_id", np.arange(len(clusters), dtype=np.int64))
    return clusters.astype({c: _dtype(c) for c in CLUSTER_COLUMNS})[list(CLUSTER_COLUMNS)]


def _check_config(cfg: ClusterConfig) -> None:
    for key in ("window_s", "step_s", "eps_m"):
        if not getattr(cfg, key) > 0:
            raise ConfigError(f"[clusters].{key} must be positive, got {getattr(cfg, key)!r}")
    if cfg.min_samples < 1:
        raise ConfigError(f"[clusters].min_samples must be at least 1, got {cfg.min_samples!r}")


def _clusters_of_behaviour(events: pd.DataFrame, cfg: ClusterConfig) -> list[np.ndarray]:
    """Index labels (of `events`) of each merged cluster of one behaviour."""
    events = events.sort_values("start_ns", kind="stable")
    start_ns = events["start_ns"].to_numpy(np.int64)
    xy = events[["start_x_m", "start_y_m"]].to_numpy(np.float64)
    window_ns = int(cfg.window_s * 1e9)
    graph = _neighbour_graph(xy, start_ns, cfg.eps_m, window_ns)
    step_ns = max(1, int(cfg.step_s * 1e9))
    window_starts = _window_starts(start_ns, window_ns, step_ns)
    lo = np.searchsorted(start_ns, window_starts, side="left")
    hi = np.searchsorted(start_ns, window_starts + window_ns, side="left")
    may = np.r_[0, np.cumsum(np.diff(graph.indptr) > 0)]  # events with a neighbour, cumulated
    blocks: list[csr_matrix] = []
    node_event: list[np.ndarray] = []
    seen: set[tuple[int, int]] = set()
    for a, b in zip(lo.tolist(), hi.tolist()):
        few = may[b] - may[a] < cfg.min_samples and cfg.min_samples > 1
        if b - a < cfg.min_samples or few or (a, b) in seen:
            continue  # no cluster possible, or the same events as a window already clustered
        seen.add((a, b))
        blocks.append(graph[a:b, a:b])
        node_event.append(np.arange(a, b))
    if not blocks:
        return []
    # one DBSCAN over all windows at once: a block-diagonal graph has no edge between windows,
    # so each block is clustered exactly as it would be alone (one call, not one per window)
    dbscan = DBSCAN(eps=cfg.eps_m, min_samples=cfg.min_samples, metric="precomputed")
    labels = dbscan.fit_predict(_sorted_by_distance(block_diag(blocks, format="csr")))
    event = np.concatenate(node_event)[labels >= 0]
    labels = labels[labels >= 0]
    if not len(labels):
        return []
    order = np.argsort(labels, kind="stable")
    event, labels = event[order], labels[order]
    chained = labels[1:] == labels[:-1]  # consecutive members of one window's cluster
    src, dst = event[:-1][chained], event[1:][chained]
    links = coo_matrix((np.ones(len(src)), (src, dst)), shape=(len(events), len(events)))
    _, component = connected_components(links, directed=False)
    in_cluster = np.zeros(len(events), dtype=bool)
    in_cluster[event] = True
    index = events.index.to_numpy()
    return [index[(component == c) & in_cluster] for c in np.unique(component[in_cluster])]


def _window_starts(start_ns: np.ndarray, window_ns: int, step_ns: int) -> np.ndarray:
    """The starts of the sliding windows whose events differ, one per distinct set.

    The windows start at s0 + k * step_ns (s0 = first event - window + step, k = 0, 1, ...)
    up to the last event, and window s holds the events at s <= t < s + window_ns. What a
    window holds changes only where s passes t - window_ns + 1 or t + 1 of some event, so
    the first grid start past each such point stands for every window up to the next: at
    most two per event, however long the time span (a clock that jumps by years enumerates
    nothing in between). Same windows, in the same order, as the whole grid with repeats
    dropped.
    """
    s0 = int(start_ns[0]) - window_ns + step_ns
    change = np.unique(np.r_[start_ns - window_ns + 1, start_ns + 1, s0])
    change = change[change >= s0]
    first = s0 + -((s0 - change) // step_ns) * step_ns  # the first grid start >= each change
    until = np.r_[change[1:], np.iinfo(np.int64).max]
    keep = (first < until) & (first <= start_ns[-1])
    starts: np.ndarray = first[keep]
    return starts


def _sorted_by_distance(graph: csr_matrix) -> csr_matrix:
    """Each row's entries by increasing distance, as DBSCAN wants them (else it sorts slowly)."""
    row = np.repeat(np.arange(graph.shape[0]), np.diff(graph.indptr))
    order = np.lexsort((graph.data, row))
    return csr_matrix((graph.data[order], graph.indices[order], graph.indptr), shape=graph.shape)


def _neighbour_graph(
    xy: np.ndarray, start_ns: np.ndarray, eps_m: float, window_ns: int
) -> csr_matrix:
    """Sparse distances between events within eps_m that can share a window (DBSCAN input).

    Pairs further apart in time than a window never meet in one, so they are left out; the
    stored distance is nudged above zero because sparse DBSCAN treats a missing entry (and
    so an implicit zero) as "not a neighbour".
    """
    pairs = cKDTree(xy).query_pairs(eps_m, output_type="ndarray")
    pairs = pairs[np.abs(start_ns[pairs[:, 0]] - start_ns[pairs[:, 1]]) < window_ns]
    dist = np.hypot(*(xy[pairs[:, 0]] - xy[pairs[:, 1]]).T) + 1e-9
    rows = np.r_[pairs[:, 0], pairs[:, 1]]
    cols = np.r_[pairs[:, 1], pairs[:, 0]]
    n = len(xy)
    return coo_matrix((np.r_[dist, dist], (rows, cols)), shape=(n, n)).tocsr()


def _cluster_row(
    columns: dict[str, np.ndarray], members: np.ndarray, tables: LogTables
) -> dict[str, object]:
    """One cluster's row from the event columns at the member positions."""

    def of(name: str) -> np.ndarray:
        picked: np.ndarray = columns[name][members]
        return picked

    yaw = of("start_yaw_rad")
    junction = of("junction_id")
    junction = junction[junction != NO_JUNCTION]
    return {
        **member_fields(of, tables),
        "junction_id": int(np.bincount(junction).argmax()) if len(junction) else NO_JUNCTION,
        "heading_rad": float(np.arctan2(np.sin(yaw).mean(), np.cos(yaw).mean())),
    }


def member_fields(of: Callable[[str], np.ndarray], tables: LogTables) -> dict[str, object]:
    """The columns a group of member events shares whatever grouped them (a DBSCAN cluster,
    a swerve): behaviour, frame and time range, the box of their start locations, members,
    event ids, the ego's membership and the box's distance to the nearest junction.
    `of(column)` gives the member events' values of an EVENT_COLUMNS column."""
    start_x, start_y = of("start_x_m"), of("start_y_m")
    box = (float(start_x.min()), float(start_y.min()), float(start_x.max()), float(start_y.max()))
    track_ids = tuple(sorted({int(t) for t in of("track_id")}))
    return {
        "behaviour": str(of("behaviour")[0]),
        "first_frame": int(of("first_frame").min()),
        "last_frame": int(of("last_frame").max()),
        "start_ns": int(of("start_ns").min()),
        "end_ns": int(of("end_ns").max()),
        "min_x_m": box[0],
        "min_y_m": box[1],
        "max_x_m": box[2],
        "max_y_m": box[3],
        "members": len(track_ids),
        "member_ids": track_ids,
        "event_ids": tuple(sorted(int(e) for e in of("event_id"))),
        "ego_member": EGO_TRACK_ID in track_ids,
        "junction_dist_m": min(
            (box_polygon_distance_m(box, poly) for poly in tables.junctions["polygon"]),
            default=float("inf"),
        ),
    }


def _dtype(column: str) -> str:
    if column == "behaviour":
        return "str"
    if column in ("member_ids", "event_ids"):
        return "object"
    if column == "ego_member":
        return "bool"
    if column.endswith(("_m", "_rad")):
        return "float64"
    return "int64"
