from __future__ import annotations

from pathlib import Path

import pytest

from audit.config import AuditConfig, config_from_mapping, load_config, parse_topic_overrides
from audit.errors import ConfigError
from audit.ingest.tables import DEFAULT_TOPICS, Role


def test_defaults_are_the_contract_topics() -> None:
    cfg = AuditConfig()
    assert cfg.topic(Role.EGO_ODOMETRY) == DEFAULT_TOPICS[Role.EGO_ODOMETRY]
    assert cfg.clusters.eps_m == 5.0 and cfg.clusters.window_s == 20.0
    assert cfg.clusters.min_samples == 2


def test_toml_sections_and_topics(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text(
        '[topics]\nego_odometry = "/odom"\n[clusters]\neps_m = 3\n'
        '[rules.traffic_light]\nstop_line_tolerance_cm = 700\n[invoke]\nmode = "uncertainty"\n'
    )
    cfg = load_config(p)
    assert cfg.topic(Role.EGO_ODOMETRY) == "/odom"
    assert cfg.clusters.eps_m == 3.0 and isinstance(cfg.clusters.eps_m, float)
    assert cfg.rule_params["traffic_light"]["stop_line_tolerance_cm"] == 700
    assert cfg.invoke.mode == "uncertainty"


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"clusters": {"epsilon": 3}}, "unknown key 'epsilon'"),
        ({"nonsense": 1}, "unknown key 'nonsense'"),
        ({"topics": {"front_cam": "/x"}}, "unknown role 'front_cam'"),
        ({"invoke": {"mode": "sometimes"}}, "not one of always, uncertainty"),
        ({"clusters": {"min_samples": "two"}}, "expected int"),
        ({"workers": 0}, "positive integer"),
        (
            {"invoke": {"calibrated_quantile": 1.5}},
            r"calibrated_quantile: 1.5 is not in \[0.0, 1.0\]",
        ),
        ({"invoke": {"threshold": "adaptive"}}, "not one of dynamic, static, calibrated"),
    ],
)
def test_bad_config_names_the_key(data: dict[str, object], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        config_from_mapping(data)


def test_missing_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[clusters\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_topic_overrides() -> None:
    assert parse_topic_overrides(["ego_odometry=/odom"]) == {Role.EGO_ODOMETRY: "/odom"}
    with pytest.raises(ConfigError, match="ROLE=NAME"):
        parse_topic_overrides(["/odom"])
    with pytest.raises(ConfigError, match="unknown role"):
        parse_topic_overrides(["odom=/odom"])
