"""The same seed gives the same messages; another seed gives another drive."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("libsumo")

from rosbags.rosbag1 import Reader

from audit.sim import SimConfig, simulate


def _raw(path: Path) -> list[tuple[str, int, bytes]]:
    with Reader(path) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


def _run(tmp: Path, name: str, seed: int) -> Path:
    cfg = SimConfig(
        scenario="intersection",
        vehicles=25,
        duration_s=6.0,
        seed=seed,
        warmup_s=3.0,
        out=tmp / f"{name}.bag",
        flip_rate_per_min=10.0,
    )
    return simulate(cfg)[0]


def test_same_seed_same_messages(tmp_path: Path) -> None:
    a = _raw(_run(tmp_path, "a", 21))
    b = _raw(_run(tmp_path, "b", 21))
    assert len(a) > 100
    assert a == b
    assert (tmp_path / "a.manifest.csv").read_bytes() == (tmp_path / "b.manifest.csv").read_bytes()


def test_other_seed_other_messages(tmp_path: Path) -> None:
    a = _raw(_run(tmp_path, "a", 21))
    c = _raw(_run(tmp_path, "c", 22))
    assert a != c
