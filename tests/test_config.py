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
        '[rules.traffic_light]\nfirst_in_line_cm = 700\n[invoke]\nmode = "uncertainty"\n'
    )
    cfg = load_config(p)
    assert cfg.topic(Role.EGO_ODOMETRY) == "/odom"
    assert cfg.clusters.eps_m == 3.0 and isinstance(cfg.clusters.eps_m, float)
    assert cfg.rule_params["traffic_light"]["first_in_line_cm"] == 700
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


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[align]\ntolerance_ms = -5", "[align].tolerance_ms: must be at least 0"),
        ("[perception]\nbatch = 0", "[perception].batch: must be at least 1"),
        ("[report]\nmax_pictures = -3", "[report].max_pictures: must be at least 0"),
        ("[signals]\nstop_speed_mps = -1.0", "[signals].stop_speed_mps: must be at least 0"),
        ("[signals]\nlookahead_s = inf", "[signals].lookahead_s: expected a finite number"),
        ("[invoke]\nstatic_threshold = nan", "[invoke].static_threshold: expected a finite"),
        ("[clusters]\neps_m = -1.0", "[clusters].eps_m: must be at least 0"),
    ],
)
def test_out_of_range_values_are_one_line_naming_the_key(
    text: str, needle: str, tmp_path: Path
) -> None:
    """Each was once accepted: a negative tolerance matched nothing, a negative picture count
    dropped the last pictures, an infinite look-ahead crashed with a traceback."""
    path = tmp_path / "c.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert needle in str(err.value) and str(path) in str(err.value)


def test_infinite_static_threshold_is_allowed() -> None:
    cfg = config_from_mapping({"invoke": {"static_threshold": float("inf")}})
    assert cfg.invoke.static_threshold == float("inf")  # never invoke: a legitimate setting


def test_parameters_for_a_pack_that_does_not_exist_are_refused(tmp_path: Path) -> None:
    import argparse

    from audit.config import build_config

    path = tmp_path / "c.toml"
    path.write_text("[rules.trafic_light]\nfirst_in_line_cm = 500\n")
    with pytest.raises(ConfigError, match=r"\[rules.trafic_light\]: no rule pack named"):
        build_config(argparse.Namespace(config=str(path)))
    path.write_text("[rules.obstacle]\nmin_cluster_members = 3\n")  # a pack this run skips
    cfg = build_config(argparse.Namespace(config=str(path), rules=["traffic_light"]))
    assert cfg.rule_params["obstacle"]["min_cluster_members"] == 3


def test_threshold_nan_on_the_command_line_is_refused() -> None:
    import argparse

    from audit.config import build_config

    with pytest.raises(ConfigError, match="--threshold 'nan'"):
        build_config(argparse.Namespace(threshold="nan"))
