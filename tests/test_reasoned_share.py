"""Never a silent clean: a log whose claimed frames were mostly not reasoned on (an uncertainty
gate, a threshold) is warned about in its report.md, summary.json, run-summary.json and the
run's index.md, which also shows the frames reasoned per log (issue 15, item 3)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from audit.cli import main
from audit.config import AuditConfig, config_from_mapping
from audit.errors import ConfigError

SAMPLES = Path(__file__).resolve().parents[1] / "sample_bags"
BAG = SAMPLES / "town_grid_100.bag"  # 400 frames, labels on every frame, two label errors
GATE = ["--perception", "--invoke", "uncertainty", "--threshold", "0.2"]  # aleatoric <= -0.5


def _outputs(out: Path) -> tuple[dict[str, Any], dict[str, Any], str, str]:
    summary = json.loads((out / "town_grid_100.bag" / "summary.json").read_text())
    entry = json.loads((out / "run-summary.json").read_text())["bags"][0]
    report = (out / "town_grid_100.bag" / "report.md").read_text()
    return summary, entry, report, (out / "index.md").read_text()


def test_a_gate_that_reasons_on_no_frame_is_warned_about_everywhere(tmp_path: Path) -> None:
    # the label stream's two errors go unaudited: no finding, exit 0, and now not silently
    assert main([str(BAG), *GATE, "--out", str(tmp_path), "--quiet"]) == 0
    summary, entry, report, index = _outputs(tmp_path)
    assert summary["findings"] == 0 and summary["frames_reasoned"] == 0
    assert summary["frames_claimed"] == 400 and summary["frames_claimed_reasoned"] == 0
    warned = [w for w in summary["warnings"] if "claimed frames were reasoned on" in w]
    assert len(warned) == 1 and "only 0 of the 400" in warned[0]
    assert "min_reasoned_share = 0.5" in warned[0] and "--invoke always" in warned[0]
    assert summary["too_few_reasoned"] == warned[0]
    # the nightly job's file
    assert entry["too_few_reasoned"] is True and warned[0] in entry["warnings"]
    assert (entry["frames_claimed"], entry["frames_claimed_reasoned"]) == (400, 0)
    # the person's pages: the report says it at the top, not "No rule fired"
    head = report.split("## Evidence coverage")[0]
    assert f"**Warning:** {warned[0]}." in head
    assert "No rule fired on any claim stream." not in report
    assert "the rest were not audited" in head
    assert "| 0 of 400 (0 of 400 claimed) |" in index
    assert "**Warning:** 1 of the audited logs had too few" in index
    assert f"{BAG} (0 of 400 claimed frames)" in index


def test_every_frame_reasoned_gives_no_warning_and_the_index_shows_it(tmp_path: Path) -> None:
    assert main([str(BAG), "--out", str(tmp_path), "--quiet"]) == 1  # the two label errors
    summary, entry, report, index = _outputs(tmp_path)
    assert summary["frames_claimed_reasoned"] == summary["frames_claimed"] == 400
    assert "too_few_reasoned" not in summary and entry["too_few_reasoned"] is False
    assert not [w for w in summary["warnings"] if "claimed frames" in w]
    assert "**Warning:**" not in report and "**Warning:**" not in index
    assert "| 400 of 400 (400 of 400 claimed) |" in index


def test_the_share_is_configurable(tmp_path: Path) -> None:
    config = tmp_path / "audit.toml"
    config.write_text("[report]\nmin_reasoned_share = 0.0\n")
    args = [str(BAG), *GATE, "--config", str(config), "--out", str(tmp_path / "o"), "--quiet"]
    assert main(args) == 0
    summary, entry, _, index = _outputs(tmp_path / "o")
    assert summary["frames_claimed_reasoned"] == 0 and "too_few_reasoned" not in summary
    assert entry["too_few_reasoned"] is False and "**Warning:**" not in index


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_the_share_is_a_share(bad: float) -> None:
    assert AuditConfig().report.min_reasoned_share == 0.5
    with pytest.raises(ConfigError, match="min_reasoned_share"):
        config_from_mapping({"report": {"min_reasoned_share": bad}})
