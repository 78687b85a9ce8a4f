"""Every claim stream of a log, frame by frame, as the reasoning floor's `ClaimStream`s.

frames.csv lists every frame of every audited claim stream (docs/findings.md); the facts
hold only the frames a light governs and the reasoning ran on, so the pipeline hands the
whole streams over as plain tuples.
"""

from __future__ import annotations

import numpy as np

from audit.ingest.tables import LogTables
from datalog.findings import ClaimStream
from datalog.vocab import ObstacleClaim

NO_LIGHT = "none"  # a light stream's claim on a frame where it claims no light


def claim_streams(tables: LogTables) -> list[ClaimStream]:
    """The light and object claim streams of `tables`, one value per frame of the log."""
    n = tables.n_frames
    streams = []
    for source, claims in tables.light_claims.items():
        states = np.full(n, NO_LIGHT, dtype=object)
        ids = np.zeros(n, dtype=np.int64)
        f = claims["frame"].to_numpy(np.int64)
        ok = claims["has_light"].to_numpy(bool) & (f >= 0) & (f < n)
        states[f[ok]] = claims["state"].astype(str).to_numpy()[ok]
        ids[f[ok]] = claims["light_id"].to_numpy(np.int64)[ok]
        streams.append(
            ClaimStream(
                str(source),
                "light",
                tuple(str(s) for s in states),
                light_ids=tuple(int(i) for i in ids),
            )
        )
    for source, objects in tables.object_claims.items():
        f = objects["frame"].to_numpy(np.int64)
        counts = np.bincount(f[(f >= 0) & (f < n)], minlength=n)[:n]
        streams.append(
            ClaimStream(
                str(source),
                "objects",
                (ObstacleClaim.NONE.value,) * n,
                objects=tuple(int(c) for c in counts),
            )
        )
    return sorted(streams, key=lambda s: s.source)
