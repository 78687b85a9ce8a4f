"""Vectorised signal layer: tables from ingest in, per-frame Datalog signal facts out.

    events = build_events(tables, cfg.signals)          # EVENT_COLUMNS
    clusters = build_clusters(events, tables, cfg.clusters)  # CLUSTER_COLUMNS
    facts = build_facts(tables, events, clusters, cfg.signals)  # {predicate: [row, ...]}

The ego is the track EGO_TRACK_ID (-1) in events and clusters.
"""

from __future__ import annotations

from audit.signals.clusters import CLUSTER_COLUMNS, build_clusters
from audit.signals.events import EVENT_COLUMNS, build_events
from audit.signals.facts import build_facts
from audit.signals.tracks import EGO_TRACK_ID

__all__ = [
    "CLUSTER_COLUMNS",
    "EGO_TRACK_ID",
    "EVENT_COLUMNS",
    "build_clusters",
    "build_events",
    "build_facts",
]
