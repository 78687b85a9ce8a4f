"""The evidential head and loss against hand computations (Sensoy et al. 2018)."""

from __future__ import annotations

import math

import pytest
import torch
from torch.distributions import Dirichlet, kl_divergence

from perception.evidential import (
    aleatoric_uncertainty,
    annealing_coefficient,
    dirichlet_alpha,
    epistemic_uncertainty,
    evidential_mse_loss,
    expected_probability,
    kl_to_uniform,
)


def test_alpha_is_relu_evidence_plus_one() -> None:
    alpha = dirichlet_alpha(torch.tensor([[-3.0, 0.5], [2.0, -0.1]]))
    assert torch.allclose(alpha, torch.tensor([[1.0, 1.5], [3.0, 1.0]]))


def test_loss_matches_hand_computation_when_evidence_is_correct() -> None:
    # alpha = (2, 1), y = (1, 0): S = 3, p = (2/3, 1/3);
    # error = 2 * (1/3)^2 = 2/9, variance = 2 * (2/9) / (S + 1) = 1/9,
    # alpha_tilde = (1, 1) so the KL term vanishes whatever its weight.
    alpha = torch.tensor([[2.0, 1.0]])
    y = torch.tensor([[1.0, 0.0]])
    for weight in (0.0, 0.5, 1.0):
        assert evidential_mse_loss(alpha, y, weight).item() == pytest.approx(1 / 3)


def test_loss_matches_hand_computation_when_evidence_is_wrong() -> None:
    # alpha = (2, 1), y = (0, 1): error = 2 * (2/3)^2 = 8/9, variance = 1/9,
    # alpha_tilde = (2, 1): KL(Dir(2, 1) || Dir(1, 1)) = ln Γ(3) - ln Γ(2) - ln Γ(2) - ln Γ(1)
    #   + (2 - 1) (ψ(2) - ψ(3)) = ln 2 - 1/2.
    alpha = torch.tensor([[2.0, 1.0]])
    y = torch.tensor([[0.0, 1.0]])
    assert evidential_mse_loss(alpha, y, 0.0).item() == pytest.approx(1.0)
    assert evidential_mse_loss(alpha, y, 1.0).item() == pytest.approx(0.5 + math.log(2))
    assert evidential_mse_loss(alpha, y, 0.5).item() == pytest.approx(
        1.0 + 0.5 * (math.log(2) - 0.5)
    )


def test_loss_is_batch_mean() -> None:
    alpha = torch.tensor([[2.0, 1.0], [2.0, 1.0]])
    y = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    assert evidential_mse_loss(alpha, y, 0.0).item() == pytest.approx((1 / 3 + 1.0) / 2)


def test_kl_is_zero_for_uniform_dirichlet() -> None:
    for c in (2, 3, 6):
        assert kl_to_uniform(torch.ones(4, c)).abs().max().item() < 1e-6


def test_kl_matches_torch_distributions() -> None:
    alpha = torch.tensor([[2.0, 1.0, 5.5], [1.2, 7.0, 1.0]], dtype=torch.float64)
    expected = kl_divergence(Dirichlet(alpha), Dirichlet(torch.ones_like(alpha)))
    assert torch.allclose(kl_to_uniform(alpha), expected)


def test_uncertainties_follow_the_paper() -> None:
    alpha = torch.tensor([[1.0, 1.0], [9.0, 1.0]])
    assert torch.allclose(expected_probability(alpha), torch.tensor([[0.5, 0.5], [0.9, 0.1]]))
    assert torch.allclose(aleatoric_uncertainty(alpha), torch.tensor([-0.5, -0.9]))
    assert torch.allclose(epistemic_uncertainty(alpha), torch.tensor([1.0, 0.2]))


def test_annealing_coefficient() -> None:
    assert annealing_coefficient(1, 10) == pytest.approx(0.1)
    assert annealing_coefficient(10, 10) == 1.0
    assert annealing_coefficient(25, 10) == 1.0
    assert annealing_coefficient(3, 0) == 1.0
