"""Outlier exposure: generic corruptions, the zero-evidence loss and its training option."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import torch

import audit.train
from audit.errors import ConfigError
from audit.train import run_train
from audit.train_args import add_train_arguments
from perception.errors import ModelError
from perception.evidential import dirichlet_alpha, epistemic_uncertainty, zero_evidence_loss
from perception.synthetic import traffic_light_images
from perception.train import CORRUPTIONS, TrainConfig, corrupt_images, train_light_model


def _images(n: int, seed: int) -> np.ndarray:
    return traffic_light_images(n, seed=seed)[0]


def test_corrupt_images_is_seeded_and_keeps_shape() -> None:
    images = _images(6, seed=1)
    a = corrupt_images(images, np.random.default_rng(4))
    b = corrupt_images(images, np.random.default_rng(4))
    c = corrupt_images(images, np.random.default_rng(5))
    assert a.shape == images.shape and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert not np.array_equal(a, images)


def _contrast(img: np.ndarray) -> float:
    return float(img.astype(np.float64).std())


def _sharpness(img: np.ndarray) -> float:
    grey = img.astype(np.float64).mean(axis=2)
    # squared gradients: edges carry the energy, the flat sky and road do not dilute it
    return float((np.diff(grey, axis=0) ** 2).mean() + (np.diff(grey, axis=1) ** 2).mean())


@pytest.mark.parametrize("corruption", CORRUPTIONS, ids=lambda f: f.__name__)
def test_each_corruption_degrades_the_image(corruption: object) -> None:
    img = _images(1, seed=2)[0].astype(np.float64)
    out = np.clip(corruption(img, np.random.default_rng(0)), 0, 255)  # type: ignore[operator]
    assert out.shape == img.shape
    name = getattr(corruption, "__name__", "")
    if name == "_darken_noisy":
        assert out.mean() < 0.5 * img.mean()
    elif name == "_haze":
        assert _contrast(out) < 0.6 * _contrast(img)
    elif name == "_blur":
        assert _sharpness(out) < 0.6 * _sharpness(img)
    else:  # colour cast: the channel balance moves
        ratio = out.reshape(-1, 3).mean(axis=0) / img.reshape(-1, 3).mean(axis=0)
        assert ratio.max() - ratio.min() > 0.1


def test_zero_evidence_loss_is_minimal_without_evidence() -> None:
    none = torch.ones(3, 2)
    some = torch.tensor([[5.0, 1.0], [1.0, 2.0], [3.0, 3.0]], requires_grad=True)
    assert float(zero_evidence_loss(none)) == pytest.approx(0.0, abs=1e-6)
    loss = zero_evidence_loss(some)
    assert float(loss.detach()) > 0
    torch.autograd.backward(loss)
    assert some.grad is not None and bool((some.grad[some > 1.0] > 0).all())  # evidence goes down


def test_negative_ood_weight_is_an_error() -> None:
    images, labels = traffic_light_images(8, seed=0)
    with pytest.raises(ModelError, match="ood_weight"):
        train_light_model(images, labels, TrainConfig(epochs=1, threads=1, ood_weight=-1.0))


def test_outlier_exposure_raises_uncertainty_on_corrupted_images() -> None:
    images, labels = traffic_light_images(48, seed=3)
    held_out = corrupt_images(_images(16, seed=9), np.random.default_rng(1))
    base_cfg = TrainConfig(epochs=3, batch=16, seed=0, threads=1)
    ood_cfg = TrainConfig(epochs=3, batch=16, seed=0, threads=1, ood_weight=2.0)
    base, _ = train_light_model(images, labels, base_cfg)
    exposed, report = train_light_model(images, labels, ood_cfg)
    again, _ = train_light_model(images, labels, ood_cfg)
    for a, b in zip(exposed.net.state_dict().values(), again.net.state_dict().values()):
        assert torch.equal(a, b)  # the corruptions are seeded too
    u_base = float(base.predict(held_out).epistemic.mean())
    u_exposed = float(exposed.predict(held_out).epistemic.mean())
    assert u_exposed > u_base + 0.1
    assert report.n_train + report.n_val == 48


def test_evidence_target_of_the_option_matches_the_loss() -> None:
    # alpha = ReLU(logits) + 1, so zero evidence is reachable: the loss's minimum is attainable
    alpha = dirichlet_alpha(torch.tensor([[-3.0, -0.5]]))
    assert float(epistemic_uncertainty(alpha)[0]) == pytest.approx(1.0)
    assert float(zero_evidence_loss(alpha)) == pytest.approx(0.0, abs=1e-6)


def test_cli_flag_reaches_the_train_config(monkeypatch: pytest.MonkeyPatch) -> None:
    p = argparse.ArgumentParser()
    add_train_arguments(p)
    assert p.parse_args(["tl_evidential", "--bags", "a.bag"]).ood_weight == TrainConfig.ood_weight
    assert TrainConfig.ood_weight == 0.0  # off by default: the shipped weights stay reproducible
    seen: list[TrainConfig] = []

    def fake(*args: object, train: TrainConfig, **kwargs: object) -> None:
        seen.append(train)

    monkeypatch.setattr(audit.train, "train_command", fake)
    assert run_train(p.parse_args(["tl_evidential", "--bags", "a.bag", "--ood-weight", "0.5"])) == 0
    assert seen[0].ood_weight == 0.5
    with pytest.raises(ConfigError, match="--ood-weight"):
        run_train(p.parse_args(["tl_evidential", "--bags", "a.bag", "--ood-weight", "-1"]))
