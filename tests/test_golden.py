"""Golden test: one small sample bag audited end to end gives exactly the committed outputs.

Regenerate after an intended change with `UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py`
and review the diff like code.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest

from audit.cli import main

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "town_grid_100"
BAG = ROOT / "sample_bags" / "town_grid_100.bag"

# lines that hold the machine, the paths or the clock, not the audit's result
_VOLATILE = re.compile(r"^- (input|run time|versions): .*$", re.M)


def _normalise(name: str, text: str, tmp: Path) -> str:
    text = text.replace(str(tmp), "<tmp>")
    return _VOLATILE.sub(r"- \1: <volatile>", text) if name.endswith(".md") else text


@pytest.fixture(scope="module")
def audited(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("golden")
    bag = tmp / BAG.name
    shutil.copy(BAG, bag)
    assert main([str(bag), "--out", str(tmp / "out"), "--quiet"]) == 1
    return tmp / "out" / "town_grid_100.bag"


@pytest.mark.parametrize("name", ["findings.csv", "report.md"])
def test_outputs_match_the_golden_files(audited: Path, name: str) -> None:
    got = _normalise(name, (audited / name).read_text(encoding="utf-8"), audited.parents[1])
    golden = GOLDEN / name
    if os.environ.get("UPDATE_GOLDEN"):
        golden.write_text(got, encoding="utf-8")
    assert got == golden.read_text(encoding="utf-8"), f"{name} differs from {golden}"


def test_report_links_existing_pictures(audited: Path) -> None:
    text = (audited / "report.md").read_text(encoding="utf-8")
    links = re.findall(r"\]\((img/[^)]+\.png)\)", text)
    assert links and all((audited / link).is_file() for link in links)
