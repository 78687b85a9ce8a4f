"""Option and config edge cases that once slipped through (review fixes in audit/)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from audit.config import AuditConfig, config_from_mapping
from audit.errors import ConfigError
from audit.pipeline import _frames_to_reason
from audit.run_command import _write_json_atomic, build_config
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
