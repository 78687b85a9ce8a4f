"""The committed sample bags open, decode and conform; their manifests fit them."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from test_sim_contract import EXPECTED, check_conforms  # tests/ is on sys.path (rootdir)

SAMPLES = Path(__file__).resolve().parents[1] / "sample_bags"
BAGS = sorted([*SAMPLES.glob("*.bag"), *SAMPLES.glob("*.mcap")])


def test_samples_present_and_small() -> None:
    suffixes = {p.suffix for p in BAGS}
    assert suffixes == {".bag", ".mcap"}
    assert len(BAGS) >= 4
    assert sum(p.stat().st_size for p in BAGS) <= 30 * 2**20
    assert (SAMPLES / "README.md").is_file()


@pytest.mark.parametrize("bag", BAGS, ids=[p.name for p in BAGS])
def test_sample_conforms(bag: Path) -> None:
    msgs = check_conforms(bag)
    n = len(msgs[next(t for t in EXPECTED if t.endswith("odometry"))])
    manifest = bag.with_name(f"{bag.stem}.manifest.csv")
    assert manifest.is_file()
    with manifest.open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            assert 0 <= int(row["first_frame"]) <= int(row["last_frame"]) < n
    assert bag.name in (SAMPLES / "README.md").read_text(encoding="utf-8")
