"""frames.csv is what it says (issue 15, item 2): every frame of every audited claim stream,
object streams included, and `corrected` is the logic's value wherever the logic infers one."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_rules_facts import LABELS, red_queue_scene

from audit.cli import main
from datalog import frame_verdicts, load_pack, reason
from datalog.errors import RuleError
from datalog.findings import ClaimStream
from reports.tables import FRAME_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_bags"
STAMPS = 1_700_000_000_000_000_000 + np.arange(400, dtype=np.int64) * 100_000_000


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == FRAME_COLUMNS
        return list(reader)


def _audit(tmp: Path, bag: str, *extra: str) -> Path:
    shutil.copy(SAMPLES / bag, tmp / bag)
    assert main([str(tmp / bag), "--out", str(tmp / "out"), "--quiet", *extra]) == 1
    return tmp / "out" / bag  # a log named directly: its file name (docs/findings.md)


@pytest.fixture(scope="module")
def town_grid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _audit(tmp_path_factory.mktemp("frames"), "town_grid_100.bag")


def test_every_frame_of_every_claim_stream_has_a_row(town_grid: Path) -> None:
    rows = _rows(town_grid / "frames.csv")
    sources = {"/labels/traffic_light", "/labels/objects"}
    assert {r["source"] for r in rows} == sources
    for source in sources:
        frames = [int(r["frame"]) for r in rows if r["source"] == source]
        assert frames == list(range(400))  # the log's 400 frames, not only those reasoned on
    assert {r["reasoned"] for r in rows} == {"1"}  # --invoke always


def test_corrected_is_the_logic_wherever_it_infers(town_grid: Path) -> None:
    rows = [r for r in _rows(town_grid / "frames.csv") if r["source"] == "/labels/traffic_light"]
    by_frame = {int(r["frame"]): r for r in rows}
    # the injected flip runs 246-255; the rule fires to 250, where the claim turning green
    # within the settle time keeps 251-255 from being violations, but the logic still
    # infers green there: the correction follows it (it read red,green,red before)
    for frame in range(246, 256):
        r = by_frame[frame]
        assert (r["claimed"], r["inferred"], r["corrected"]) == ("red", "green", "green"), frame
        assert r["light_id"] == "21"
    assert by_frame[251]["time_s"] == "25.100"
    for r in rows:
        assert r["corrected"] == (r["inferred"] or r["claimed"]), r
    assert by_frame[0]["claimed"] == "none" and by_frame[0]["light_id"] == ""


def test_an_obstacle_log_has_rows_and_the_estimated_obstacle(tmp_path: Path) -> None:
    folder = _audit(tmp_path, "obstacle_vehicle.bag", "--rules", "obstacle")
    rows = _rows(folder / "frames.csv")
    objects = [r for r in rows if r["source"] == "/labels/objects"]
    assert [int(r["frame"]) for r in objects] == list(range(500))
    with (folder / "findings.csv").open(encoding="utf-8", newline="") as fh:
        (finding,) = list(csv.DictReader(fh))
    first, last = int(finding["first_frame"]), int(finding["last_frame"])
    inferred = [r for r in objects if r["inferred"]]
    assert [int(r["frame"]) for r in inferred] == list(range(first, last + 1))
    for r in inferred:
        assert (r["claimed"], r["inferred"], r["corrected"]) == (
            "no_obstacle",
            "obstacle",
            "obstacle",
        )
        assert float(r["obstacle_x_m"]) == pytest.approx(float(finding["obstacle_x_m"]))
        assert float(r["obstacle_y_m"]) == pytest.approx(float(finding["obstacle_y_m"]))
    quiet = [r for r in objects if not r["inferred"]]
    assert {r["corrected"] for r in quiet} == {"no_obstacle"}
    assert all(r["obstacle_x_m"] == "" for r in quiet)
    assert all(int(r["objects"]) >= 0 for r in objects)


def test_frames_not_reasoned_keep_the_claim_and_say_so() -> None:
    facts = red_queue_scene(10, 14, claim="green")
    der = reason(facts, [load_pack("traffic_light")])
    n = len(STAMPS)
    claimed = tuple("green" if 10 <= f <= 14 else "none" for f in range(n))
    stream = ClaimStream(LABELS, "light", claimed, light_ids=(3,) * n)
    objects = ClaimStream("/labels/objects", "objects", ("no_obstacle",) * n, objects=(2,) * n)
    verdicts = frame_verdicts(der, facts, STAMPS, [stream, objects], reasoned=range(10, 15))
    assert len(verdicts) == 2 * n
    light = {v.frame: v for v in verdicts if v.source == LABELS}
    assert (light[12].claimed, light[12].inferred, light[12].corrected) == ("green", "red", "red")
    assert light[12].reasoned and not light[20].reasoned
    assert (light[20].inferred, light[20].corrected) == ("", "none")
    assert light[12].light_id == 3 and light[12].time_s == pytest.approx(1.2)
    # an inferred light state is no verdict on an object stream
    obj = {v.frame: v for v in verdicts if v.source == "/labels/objects"}
    assert (obj[12].inferred, obj[12].corrected, obj[12].objects) == ("", "no_obstacle", 2)


def test_a_stream_of_the_wrong_length_is_refused() -> None:
    facts = red_queue_scene(10, 14)
    der = reason(facts, [load_pack("traffic_light")])
    short = ClaimStream(LABELS, "light", ("none",) * 3)
    with pytest.raises(RuleError, match="3 frames of claims"):
        frame_verdicts(der, facts, STAMPS, [short])
