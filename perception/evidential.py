"""Evidential deep learning (Sensoy et al. 2018), as the paper uses it.

A network's logits become non-negative evidence (ReLU); the Dirichlet concentration is
alpha = evidence + 1 and the expected class probability p = alpha / S with S = sum(alpha).
Aleatoric uncertainty is the paper's u = -max_c p_c (in [-1, -1/C]); epistemic uncertainty is
u = C / S (in (0, 1], 1 when the network has no evidence at all).
"""

from __future__ import annotations

import torch
from torch import Tensor


def dirichlet_alpha(logits: Tensor) -> Tensor:
    """Concentration parameters alpha = ReLU(logits) + 1, so alpha >= 1 everywhere."""
    return torch.relu(logits) + 1.0


def expected_probability(alpha: Tensor) -> Tensor:
    return alpha / alpha.sum(dim=-1, keepdim=True)


def aleatoric_uncertainty(alpha: Tensor) -> Tensor:
    """The paper's aleatoric uncertainty: minus the largest expected class probability."""
    return -expected_probability(alpha).max(dim=-1).values


def epistemic_uncertainty(alpha: Tensor) -> Tensor:
    """C / S: the share of the Dirichlet's mass that is not backed by evidence."""
    return alpha.shape[-1] / alpha.sum(dim=-1)


def kl_to_uniform(alpha: Tensor) -> Tensor:
    """KL(Dir(alpha) || Dir(1, ..., 1)) per row, in closed form."""
    n_classes = alpha.shape[-1]
    strength = alpha.sum(dim=-1)
    log_norm = (
        torch.lgamma(strength)
        - torch.lgamma(torch.tensor(float(n_classes), dtype=alpha.dtype))
        - torch.lgamma(alpha).sum(dim=-1)
    )
    digamma_term = (
        (alpha - 1.0) * (torch.digamma(alpha) - torch.digamma(strength).unsqueeze(-1))
    ).sum(dim=-1)
    return log_norm + digamma_term


def annealing_coefficient(epoch: int, anneal_epochs: int) -> float:
    """lambda_t = min(1, t / T): the KL term grows in over the first T epochs."""
    if anneal_epochs <= 0:
        return 1.0
    return min(1.0, epoch / anneal_epochs)


def evidential_mse_loss(alpha: Tensor, target_onehot: Tensor, kl_weight: float) -> Tensor:
    """Mean over the batch of the paper's objective (Sensoy et al., eq. 5 plus the KL term).

    sum_j (y_j - p_j)^2 + p_j (1 - p_j) / (S + 1), plus kl_weight * KL(Dir(alpha_tilde) ||
    Dir(1)), where alpha_tilde = y + (1 - y) * alpha removes the evidence of the true class so
    that only misleading evidence is pushed towards the uniform Dirichlet.
    """
    strength = alpha.sum(dim=-1, keepdim=True)
    prob = alpha / strength
    error = ((target_onehot - prob) ** 2).sum(dim=-1)
    variance = (prob * (1.0 - prob) / (strength + 1.0)).sum(dim=-1)
    alpha_tilde = target_onehot + (1.0 - target_onehot) * alpha
    kl = kl_to_uniform(alpha_tilde)
    return (error + variance + kl_weight * kl).mean()


def zero_evidence_loss(alpha: Tensor) -> Tensor:
    """Mean KL(Dir(alpha) || Dir(1)) over the batch: the target of an out-of-distribution sample.

    Minimised at alpha = 1 (no evidence for any class), where p is uniform, the aleatoric
    uncertainty is -1/C and the epistemic one is 1 (outlier exposure for evidential nets).
    """
    return kl_to_uniform(alpha).mean()
