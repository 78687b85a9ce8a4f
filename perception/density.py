"""Feature density of a light model: how far an input's features lie from its training data.

The evidential head's uncertainty says how sure the model is *of its answer*; it can be sure of
a wrong answer on inputs unlike anything it was trained on (the shipped model at night). The
distance of the pooled features to the training features (Gaussian discriminant analysis: one
mean per class, one shared covariance; the Mahalanobis distance to the nearest class, as in Lee
et al. 2018 and Mukhoti et al. 2021, "Deep Deterministic Uncertainty") measures that other
thing: whether the input is like the training data at all. `audit train` fits it on the
training split and stores it beside the weights (`<name>.density.npz`, its sha256 in the JSON).
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.errors import ModelError

RIDGE = 1e-3  # added to the covariance's diagonal: a few feature channels never vary


@dataclass(frozen=True)
class FeatureDensity:
    means: np.ndarray  # float64 (C, D), one per class seen in training
    precision: np.ndarray  # float64 (D, D), inverse of the shared covariance

    @classmethod
    def fit(cls, features: np.ndarray, labels: np.ndarray) -> FeatureDensity:
        f = np.asarray(features, dtype=np.float64)
        y = np.asarray(labels)
        if f.ndim != 2 or len(f) != len(y) or len(f) < 2:
            raise ModelError(f"density: need (n >= 2, D) features and n labels, got {f.shape}")
        classes = np.unique(y)
        means = np.stack([f[y == c].mean(axis=0) for c in classes])
        centred = f - means[np.searchsorted(classes, y)]
        cov = centred.T @ centred / len(f) + RIDGE * np.eye(f.shape[1])
        return cls(means, np.linalg.inv(cov))

    def distance(self, features: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance (n,) of each feature row to the nearest class mean."""
        f = np.asarray(features, dtype=np.float64)
        out = np.full(len(f), np.inf)
        for m in self.means:
            d = f - m
            out = np.minimum(out, np.einsum("ij,jk,ik->i", d, self.precision, d))
        return out

    def to_bytes(self) -> bytes:
        """An .npz (plain arrays) that is the same bytes for the same arrays: np.savez stamps
        each member with the clock, which would give every retraining a new sha256."""
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
            for name, arr in (("means", self.means), ("precision", self.precision)):
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                with zf.open(info, "w") as fh:
                    np.lib.format.write_array(fh, np.ascontiguousarray(arr), allow_pickle=False)
        return buf.getvalue()


def density_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_density(path: Path, expected_sha256: str) -> FeatureDensity:
    """Load a density file after checking its sha256; plain arrays only (no pickles)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ModelError(
            f"{path}: feature density file not found (retrain with `audit train`)"
        ) from None
    except OSError as err:
        raise ModelError(f"{path}: cannot read the feature density ({err})") from err
    if density_sha256(data) != expected_sha256:
        raise ModelError(f"{path}: sha256 does not match the config's (corrupt or replaced file)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            means, precision = np.asarray(z["means"]), np.asarray(z["precision"])
    except (OSError, ValueError, KeyError) as err:
        raise ModelError(f"{path}: not a feature density file ({err})") from err
    d = precision.shape[0] if precision.ndim == 2 else -1
    if means.ndim != 2 or precision.shape != (d, d) or means.shape[1] != d:
        raise ModelError(f"{path}: malformed feature density {means.shape} / {precision.shape}")
    return FeatureDensity(means.astype(np.float64), precision.astype(np.float64))
