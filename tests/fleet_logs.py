"""Versions of a sample log with some of its label errors fixed (issue 14's tests and bench).

town_grid_100.bag has two injected label errors: a red claim on frames 92-111 and one on
246-250 while the light was green. `fix_labels` writes a copy whose label messages on the
given frames are the ground truth's (the same message type, on the same frames).
"""

from __future__ import annotations

from pathlib import Path

from rosbags.rosbag1 import Reader, Writer

SAMPLE = Path(__file__).resolve().parents[1] / "sample_bags" / "town_grid_100.bag"
LABEL, TRUTH = "/labels/traffic_light", "/ground_truth/traffic_light"
FIRST_ERROR = range(85, 120)  # around frames 92-111
SECOND_ERROR = range(240, 256)  # around frames 246-250


def fix_labels(dst: Path, frames: range, src: Path = SAMPLE) -> Path:
    """`src` with its label claims on `frames` replaced by the truth: written to `dst`."""
    dst.unlink(missing_ok=True)
    with Reader(src) as reader:
        truth_conns = [c for c in reader.connections if c.topic == TRUTH]
        truth = [raw for _c, _t, raw in reader.messages(connections=truth_conns)]
        with Writer(dst) as writer:
            conns = {}
            for c in reader.connections:
                msgdef = getattr(c.msgdef, "data", c.msgdef)
                conns[c.id] = writer.add_connection(
                    c.topic,
                    c.msgtype,
                    msgdef=msgdef,
                    md5sum=c.digest,
                    callerid=getattr(c.ext, "callerid", None),
                    latching=getattr(c.ext, "latching", None),
                )
            i = 0
            for c, stamp, raw in reader.messages():
                if c.topic == LABEL:
                    if i in frames:
                        raw = truth[i]
                    i += 1
                writer.write(conns[c.id], stamp, raw)
    return dst
