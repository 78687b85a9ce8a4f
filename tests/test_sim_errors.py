"""Bad input: one clear line, non-zero exit, no partial bag."""

from __future__ import annotations

from pathlib import Path

import pytest

from audit.cli import main
from audit.errors import SimulationError
from audit.ingest.write import BagWriter, Kind, OdometryRecord
from audit.sim import SimConfig, simulate


def test_unknown_scenario_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.bag"
    rc = main(["simulate", "--scenario", "highway", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "highway" in err[0] and "intersection" in err[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("weather", "snow"),
        ("obstacle", "moose"),
        ("container", "zip"),
        ("network", "moon"),
        ("seed", -1),  # raised a traceback from numpy
    ],
)
def test_bad_choices_name_the_key(key: str, value: object, tmp_path: Path) -> None:
    cfg = SimConfig(out=tmp_path / "x.bag", **{key: value})  # type: ignore[arg-type]
    with pytest.raises(SimulationError, match=str(value)):
        simulate(cfg)


def test_unwritable_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "missing" / "x.bag"
    rc = main(["simulate", "--duration", "2", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "missing" in err[0]
    assert not out.parent.exists()


def test_error_inside_writer_leaves_no_bag(tmp_path: Path) -> None:
    for name in ("x.bag", "x.mcap"):
        out = tmp_path / name
        with pytest.raises(RuntimeError), BagWriter(out) as w:
            w.add_topic("/odom", Kind.ODOMETRY)
            w.write("/odom", 1, OdometryRecord(0.0, 0.0, 0.0, 1.0))
            raise RuntimeError("boom")
        assert list(tmp_path.iterdir()) == []


def test_undeclared_topic_names_it(tmp_path: Path) -> None:
    with pytest.raises(SimulationError, match="/nowhere"), BagWriter(tmp_path / "x.bag") as w:
        w.write("/nowhere", 1, OdometryRecord(0.0, 0.0, 0.0, 1.0))
    assert list(tmp_path.iterdir()) == []


def test_missing_libsumo_message(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import builtins

    real_import = builtins.__import__

    def fake(name: str, *args: object, **kwargs: object) -> object:
        if name == "libsumo":
            raise ImportError("no libsumo")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(SimulationError, match=r"pip install 'commonsense-audit\[sim\]'"):
        simulate(SimConfig(out=tmp_path / "x.bag", duration_s=2.0))
    assert list(tmp_path.iterdir()) == []


def test_blocked_ego_start_tries_the_next_route(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Spider, 150 vehicles, seed 36: the best route's first edge is full at insertion time.
    With one candidate the run fails with a line that says what to change; by default the
    next candidate route is tried and the log is written."""
    import audit.sim.world as world

    cfg = SimConfig(out=tmp_path / "x.bag", network="spider", vehicles=150, duration_s=2.0, seed=36)
    monkeypatch.setattr(world, "EGO_INSERT_TRIES", 1)
    with pytest.raises(SimulationError, match=r"seed 36: .*--vehicles or another --seed"):
        simulate(cfg)
    assert not cfg.out.exists()
    monkeypatch.undo()
    simulate(cfg)
    assert cfg.out.exists()
