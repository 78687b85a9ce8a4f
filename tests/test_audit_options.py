"""Option and config edge cases that once slipped through (review fixes in audit/)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from audit.config import AuditConfig, build_config, config_from_mapping
from audit.errors import ConfigError
from audit.run.claims import frames_to_reason as _frames_to_reason
from audit.run.pipeline import audit_bag, merge_gap_frames
from audit.run.run_summary import write_json_atomic as _write_json_atomic
from reports.errors import ReportError


def test_workers_zero_is_rejected() -> None:
    with pytest.raises(ConfigError, match="--workers"):
        build_config(argparse.Namespace(workers=0))


def test_fractional_value_for_an_int_key_is_rejected() -> None:
    with pytest.raises(ConfigError, match="min_samples"):
        config_from_mapping({"clusters": {"min_samples": 2.5}})
    assert config_from_mapping({"clusters": {"min_samples": 3.0}}).clusters.min_samples == 3


def test_uncertainty_spread_survives_repeated_stamps() -> None:
    cfg = AuditConfig()
    cfg = dataclasses.replace(
        cfg, invoke=dataclasses.replace(cfg.invoke, mode="uncertainty", spread_s=1.0)
    )
    tables = cast(Any, SimpleNamespace(stamps_ns=np.zeros(5, dtype=np.int64)))
    frames = _frames_to_reason(tables, cfg, np.array([0.1, 0.9, 0.1, np.nan, 0.1]))
    assert frames is not None and 1 in frames.tolist()


def test_run_summary_write_failure_is_a_report_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ReportError, match="cannot write"):
        _write_json_atomic(blocker / "run-summary.json", {})


def test_uncertainty_spread_wider_than_the_log() -> None:
    cfg = AuditConfig()
    cfg = dataclasses.replace(
        cfg, invoke=dataclasses.replace(cfg.invoke, mode="uncertainty", spread_s=1.0)
    )
    stamps = np.arange(5, dtype=np.int64) * 100_000_000  # 10 Hz: the spread is 10 frames
    tables = cast(Any, SimpleNamespace(stamps_ns=stamps))
    frames = _frames_to_reason(tables, cfg, np.array([0.1, 0.9, 0.1, np.nan, 0.1]))
    assert frames is not None and frames.tolist() == [0, 1, 2, 4]


def test_merge_gap_from_config_and_option() -> None:
    assert config_from_mapping({"report": {"merge_gap_s": 1.5}}).report.merge_gap_s == 1.5
    with pytest.raises(ConfigError, match="merge_gap_s"):
        config_from_mapping({"report": {"merge_gap_s": -1}})
    assert build_config(argparse.Namespace(merge_gap=2.0)).report.merge_gap_s == 2.0
    for bad in (-0.5, float("nan")):
        with pytest.raises(ConfigError, match="--merge-gap"):
            build_config(argparse.Namespace(merge_gap=bad))


def test_merge_gap_in_frames() -> None:
    assert merge_gap_frames(0.0, 0.1) == 0
    assert merge_gap_frames(1.0, 0.1) == 10  # ten silent frames at 10 Hz
    assert merge_gap_frames(0.05, 0.1) == 0
    assert merge_gap_frames(0.3, 0.1) == 3  # not 2 through 0.3 / 0.1 = 2.9999...


def test_a_wide_merge_gap_leaves_one_finding_per_rule_and_source(tmp_path: Path) -> None:
    bag = Path(__file__).parent.parent / "sample_bags" / "mixed_town.bag"
    cfg = AuditConfig()

    def gap(seconds: float) -> AuditConfig:
        return dataclasses.replace(cfg, report=dataclasses.replace(cfg.report, merge_gap_s=seconds))

    split = audit_bag(bag, gap(0.0)).findings
    assert audit_bag(bag, cfg).findings == split  # the default 1 s joins nothing here
    joined = audit_bag(bag, gap(3600.0)).findings
    pairs = {(f.rule_id, f.source) for f in split}
    assert len(split) > len(pairs)  # the log has two incidents of one rule on one source
    assert {(f.rule_id, f.source) for f in joined} == pairs and len(joined) == len(pairs)
    for f in joined:
        parts = [g for g in split if (g.rule_id, g.source) == (f.rule_id, f.source)]
        assert (f.first_frame, f.last_frame) == (
            min(g.first_frame for g in parts),
            max(g.last_frame for g in parts),
        )


def test_atomic_writes_get_the_mode_a_plain_write_gets(tmp_path: Path) -> None:
    from audit.atomic import write_text_atomic

    plain = tmp_path / "plain.txt"
    plain.write_text("x", encoding="utf-8")
    atomic = tmp_path / "run-summary.json"
    write_text_atomic(atomic, "{}\n")
    assert atomic.stat().st_mode == plain.stat().st_mode  # not mkstemp's 0600
    assert atomic.read_text(encoding="utf-8") == "{}\n"


def _claims_tables(states: list[str], has_light: list[bool]) -> Any:
    import pandas as pd

    n = len(states)
    rows = pd.DataFrame(
        {"frame": np.arange(n), "has_light": has_light, "light_id": 7, "state": states}
    )
    stamps = np.arange(n, dtype=np.int64) * 100_000_000
    return SimpleNamespace(
        n_frames=n, stamps_ns=stamps, light_claims={"offline/traffic_light": rows}
    )


def test_invoke_claims_not_red_skips_the_red_claims() -> None:
    tables = _claims_tables(
        ["green", "red", "red", "green", "yellow"], [True, True, True, False, True]
    )
    unc = np.array([0.9, 0.9, 0.1, np.nan, 0.9])
    cfg = AuditConfig()
    gate = dataclasses.replace(cfg.invoke, mode="uncertainty", threshold="static")
    every = _frames_to_reason(tables, dataclasses.replace(cfg, invoke=gate), unc, 0.5)
    assert every is not None and every.tolist() == [0, 1, 4]
    gate = dataclasses.replace(gate, claims="not_red")
    not_red = _frames_to_reason(tables, dataclasses.replace(cfg, invoke=gate), unc, 0.5)
    assert not_red is not None and not_red.tolist() == [0, 4]  # frame 1's claim is red


def test_invoke_claims_from_config_and_option() -> None:
    assert config_from_mapping({"invoke": {"claims": "not_red"}}).invoke.claims == "not_red"
    with pytest.raises(ConfigError, match="claims"):
        config_from_mapping({"invoke": {"claims": "red"}})
    cfg = build_config(argparse.Namespace(invoke_claims="not_red", perception=True))
    assert cfg.invoke.claims == "not_red"
    assert AuditConfig().invoke.claims == "all"
