"""perception/density.py: the feature density of a light model (distance to its training data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from perception import FeatureDensity, ModelError, create_model, save_density
from perception.density import density_sha256, read_density
from perception.models import LightModel


def _blobs(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    a = rng.normal(0.0, 1.0, (200, 4))
    b = rng.normal(0.0, 1.0, (200, 4)) + np.array([8.0, 0.0, 0.0, 0.0])
    return np.vstack([a, b]), np.array([0] * 200 + [1] * 200)


def test_distance_is_small_near_the_data_and_large_away_from_it() -> None:
    feats, labels = _blobs(np.random.default_rng(0))
    density = FeatureDensity.fit(feats, labels)
    near = density.distance(np.array([[0.0, 0, 0, 0], [8.0, 0, 0, 0]]))
    far = density.distance(np.array([[4.0, 0, 0, 0], [0.0, 9, 0, 0]]))
    assert near.max() < 0.5
    assert far.min() > 10.0
    # on the training data itself: about chi-square with 4 degrees of freedom
    assert 3.0 < float(np.median(density.distance(feats))) < 5.0


def test_round_trip_and_sha_check(tmp_path: Path) -> None:
    density = FeatureDensity.fit(*_blobs(np.random.default_rng(1)))
    entry = save_density(density, "tl_evidential", tmp_path)
    path = tmp_path / entry["file"]
    assert entry["file"] == "tl_evidential.density.npz"
    assert entry["sha256"] == density_sha256(path.read_bytes())
    back = read_density(path, entry["sha256"])
    np.testing.assert_array_equal(back.means, density.means)
    np.testing.assert_array_equal(back.precision, density.precision)
    assert density.to_bytes() == back.to_bytes()  # same arrays, same bytes (no clock in it)
    with pytest.raises(ModelError, match="sha256 does not match"):
        read_density(path, "0" * 64)
    with pytest.raises(ModelError, match="not found"):
        read_density(tmp_path / "missing.npz", entry["sha256"])


def test_a_file_that_is_not_a_density_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.npz"
    path.write_bytes(b"not an npz")
    with pytest.raises(ModelError, match="not a feature density"):
        read_density(path, density_sha256(path.read_bytes()))
    np.savez(path, means=np.zeros((2, 3)), precision=np.zeros((4, 4)))
    with pytest.raises(ModelError, match="malformed"):
        read_density(path, density_sha256(path.read_bytes()))


def test_light_model_with_a_density_gives_the_same_alpha_and_a_distance() -> None:
    torch.manual_seed(0)
    model = create_model("tl_evidential")
    assert isinstance(model, LightModel)
    images = np.random.default_rng(2).integers(0, 255, (12, 48, 64, 3), dtype=np.uint8)
    plain = model.predict(images, batch=5)
    assert np.isnan(plain.distance).all()
    feats = model.embeddings(images, batch=5)
    model.density = FeatureDensity.fit(feats, np.array([0, 1] * 6))
    with_density = model.predict(images, batch=5)
    np.testing.assert_allclose(with_density.alpha, plain.alpha, rtol=1e-5)
    np.testing.assert_allclose(with_density.distance, model.density.distance(feats), rtol=1e-6)


def test_a_density_of_the_wrong_width_is_refused_on_load(tmp_path: Path) -> None:
    import json
    import shutil

    from perception.weights import WEIGHTS_DIR, load_light_model

    for path in WEIGHTS_DIR.glob("tl_evidential.*"):
        shutil.copy(path, tmp_path)
    entry = save_density(
        FeatureDensity.fit(*_blobs(np.random.default_rng(3))), "tl_evidential", tmp_path
    )
    meta = json.loads((tmp_path / "tl_evidential.json").read_text())
    meta["metrics"]["density"] = entry
    (tmp_path / "tl_evidential.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="4 features, the network 128"):
        load_light_model("tl_evidential", tmp_path)
