"""Config values that crash or hang (issue 13, item 4): every number is range-checked with one
line naming the key and its allowed range (exit 2), and what a value still allowed asks for
is bounded by the log's own length."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from bagfactory import START_NS, BagSpec, write_bag
from hostile import OBJECTS, assert_clean, good_log, run_cli

from audit.cli import main
from audit.config import _SECTIONS, config_from_mapping
from audit.errors import ConfigError

UNBOUNDED_OK = {("invoke", "static_threshold")}  # inf: never invoke, -inf: every frame


def _numeric_keys() -> list[tuple[str, str, type]]:
    keys = []
    for section, cls in _SECTIONS.items():
        for f in dataclasses.fields(cls):
            default = getattr(cls(), f.name)
            number = isinstance(default, int | float) and not isinstance(default, bool)
            if number and (section, f.name) not in UNBOUNDED_OK:
                keys.append((section, f.name, type(default)))
    return keys


@pytest.mark.parametrize(("section", "key", "kind"), _numeric_keys(), ids=lambda v: str(v))
def test_every_number_of_the_config_is_bounded(section: str, key: str, kind: type) -> None:
    huge = 10**18 if kind is int else 1e300
    with pytest.raises(
        ConfigError, match=rf"\[{section}\]\.{key}: .*(allowed: |is not in )\["
    ) as err:
        config_from_mapping({section: {key: huge}})
    assert "\n" not in str(err.value)
    config_from_mapping({section: {key: getattr(_SECTIONS[section](), key)}})  # defaults pass


@pytest.mark.parametrize("key", ["frames_per_kb", "workers"])
def test_top_level_counts_are_bounded(key: str) -> None:
    with pytest.raises(ConfigError, match=rf"{key} must be a positive integer, at most"):
        config_from_mapping({key: 10**18})


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("clusters", "window_s", 1e300),
        ("clusters", "step_s", 1e300),
        ("signals", "lookahead_s", 1e18),
        ("signals", "lane_change_window_s", 1e300),
        ("signals", "claim_settle_s", 1e6),
    ],
)
def test_the_issues_values_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], section: str, key: str, value: float
) -> None:
    log = good_log(tmp_path)
    config = tmp_path / "hostile.toml"
    config.write_text(f"[{section}]\n{key} = {value!r}\n", encoding="utf-8")
    code = main([str(log), "--config", str(config), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    (line,) = err.splitlines()
    assert line.startswith(f"audit: error: {config}: [{section}].{key}: ") and "allowed: [0" in line


def test_a_long_settle_time_on_a_fast_clock_is_bounded_by_the_log(tmp_path: Path) -> None:
    """claim_settle_s at its largest (an hour) on a log whose frames are 1 us apart: 3.6e9
    frames of look-ahead, where the log has 60 (the old loop ran once per look-ahead frame)."""
    claims = [(True, 1, 2)] * 30 + [(True, 1, 0)] * 30  # a claimed light that turns red
    spec = BagSpec(
        frames=60,
        objects=OBJECTS,
        light_claims={"/labels/traffic_light": claims},
        stamp_ns=lambda i: START_NS + i * 1000,
    )
    fast = write_bag(tmp_path / "fast_clock.bag", spec)
    good = good_log(tmp_path)
    config = tmp_path / "settle.toml"
    config.write_text("[signals]\nclaim_settle_s = 3600.0\nclaim_hold_s = 3600.0\n")
    run = run_cli([str(fast), str(good), "--config", str(config)], tmp_path / "out")
    assert_clean(run)
    assert run.code in (0, 1) and not run.error_lines(), run.stderr
    assert run.entry(fast)["status"] == "ok" and run.entry(good)["status"] == "ok"
    assert run.seconds < 30, run.seconds
