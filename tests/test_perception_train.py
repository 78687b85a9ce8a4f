"""Training on arrays: one short smoke test by default, the real runs marked slow."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from perception.errors import ModelError
from perception.raster import RASTER_CHANNELS, Pose, rasterize
from perception.synthetic import darken, traffic_light_images
from perception.train import (
    TrainConfig,
    class_metrics,
    split_indices,
    train_behaviour_model,
    train_light_model,
)
from perception.zoo import BEHAVIOUR_LABELS


def test_light_training_smoke_is_deterministic() -> None:
    images, labels = traffic_light_images(24, seed=3)
    # one thread: on a loaded shared CPU two threads wait on each other at every op
    cfg = TrainConfig(epochs=1, batch=8, seed=5, threads=1)
    seen: list[int] = []
    m1, r1 = train_light_model(images, labels, cfg, progress=lambda s: seen.append(s.epoch))
    m2, r2 = train_light_model(images, labels, cfg)
    assert seen == [1]
    assert r1.n_train + r1.n_val == 24 and r1.n_val > 0
    assert set(r1.per_class) == {"not_red", "red"}
    assert sum(c.support for c in r1.per_class.values()) == r1.n_val
    for a, b in zip(m1.net.state_dict().values(), m2.net.state_dict().values()):
        assert torch.equal(a, b)
    assert r1.accuracy == r2.accuracy
    assert r1.to_dict()["history"][0]["epoch"] == 1


def test_behaviour_training_smoke_accepts_label_names() -> None:
    rasters, labels = _behaviour_rasters(12, seed=0)
    model, report = train_behaviour_model(
        rasters,
        np.array([BEHAVIOUR_LABELS[i] for i in labels]),
        TrainConfig(epochs=1, batch=6, threads=1),
    )
    assert report.n_train + report.n_val == 12
    assert model.predict(rasters[:2]).alpha.shape == (2, len(BEHAVIOUR_LABELS))


def test_unknown_label_name_is_an_error() -> None:
    rasters, _ = _behaviour_rasters(4, seed=0)
    with pytest.raises(ModelError, match="unknown label 'reverse'"):
        train_behaviour_model(rasters, np.array(["reverse"] * 4), TrainConfig(epochs=1, threads=1))


def test_split_keeps_groups_whole() -> None:
    groups = np.repeat(np.arange(10), 7)
    train, val = split_indices(len(groups), 0.3, seed=1, groups=groups)
    assert len(train) + len(val) == 70 and not set(train) & set(val)
    assert not set(groups[train]) & set(groups[val])
    assert 14 <= len(val) <= 35


def test_class_metrics_by_hand() -> None:
    truth = np.array([1, 1, 0, 0, 0])
    pred = np.array([1, 0, 0, 0, 1])
    m = class_metrics(truth, pred, ("not_red", "red"))
    assert m["red"].precision == 0.5 and m["red"].recall == 0.5 and m["red"].support == 2
    assert m["not_red"].recall == pytest.approx(2 / 3)


def _behaviour_rasters(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Trails that bend like each class: the heading change and lateral offset tell them apart."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, len(RASTER_CHANNELS), 64, 64), dtype=np.uint8)
    labels = rng.integers(0, len(BEHAVIOUR_LABELS), n)
    for i, c in enumerate(labels):
        s = np.linspace(0.0, 1.0, 15)  # 0: oldest, 1: now
        if c in (2, 3):  # a quarter-turn arc of radius 10 m: came in from the side
            phi = (1.0 - s) * 1.5
            side = -1.0 if c == 2 else 1.0
            f, y = -10.0 * np.sin(phi), side * 10.0 * (1.0 - np.cos(phi))
        else:  # straight back, with a lateral offset for a lane change
            lat = {0: -3.5, 1: 3.5}.get(int(c), 0.0)
            f, y = -14.0 * (1.0 - s), lat * (1.0 - s) ** 2
        y = y + rng.normal(0, 0.2, len(s))
        junction = [np.array([[-8.0, -8.0], [8.0, -8.0], [8.0, 8.0], [-8.0, 8.0]])]
        out[i] = rasterize(
            Pose(0.0, 0.0, 0.0),
            (4.5, 1.9),
            areas=junction if c in (2, 3, 4) else [],
            trail_xy_m=np.stack([f, y], axis=1),
        )
    return out, labels


@pytest.mark.slow
def test_light_model_learns_synthetic_lights_and_darkness_hurts_recall() -> None:
    images, labels = traffic_light_images(800, seed=1)
    model, report = train_light_model(images, labels, TrainConfig(epochs=8))
    assert report.accuracy >= 0.95
    test_x, test_y = traffic_light_images(300, seed=99)
    clear = model.predict(test_x)
    assert np.mean(clear.label == test_y) >= 0.95
    dark = model.predict(darken(test_x))
    assert dark.is_red[test_y == 1].mean() < clear.is_red[test_y == 1].mean() - 0.3


@pytest.mark.slow
def test_behaviour_model_learns_synthetic_trails() -> None:
    rasters, labels = _behaviour_rasters(300, seed=2)
    # straight and lane_follow differ only by the junction under the vehicle
    _, report = train_behaviour_model(rasters, labels, TrainConfig(epochs=5, lr=3e-3))
    assert report.accuracy >= 0.8


def test_balanced_draws_and_macro_f1_selection() -> None:
    from perception.train import _sample_weights, macro_f1

    y = np.array([0, 0, 0, 0, 1])
    w = _sample_weights(y, 1.0).numpy()
    assert w[:4].sum() == pytest.approx(w[4])  # each class drawn equally often
    assert _sample_weights(y, 0.5).numpy().tolist() == [0.5, 0.5, 0.5, 0.5, 1.0]  # 4 ** -0.5
    assert macro_f1(np.array([0, 0, 1, 1]), np.array([0, 0, 1, 1])) == 1.0
    assert macro_f1(np.array([0, 0, 0, 1]), np.array([0, 0, 0, 0])) == pytest.approx(
        (6 / 7 + 0.0) / 2
    )
    images, labels = traffic_light_images(48, seed=3)
    for bad in (TrainConfig(epochs=1, balance=-1.0), TrainConfig(epochs=1, select="loss")):
        with pytest.raises(ModelError):
            train_light_model(images, labels, bad)
    cfg = TrainConfig(epochs=2, batch=16, balance=1.0, select="macro_f1", seed=1, threads=1)
    a, report = train_light_model(images, labels, cfg)
    b, _ = train_light_model(images, labels, cfg)
    for x, z in zip(a.net.state_dict().values(), b.net.state_dict().values(), strict=True):
        assert torch.equal(x, z)  # balanced draws are seeded too
    assert 1 <= report.best_epoch <= 2
