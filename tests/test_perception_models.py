"""Every registered model runs forward; the registry guards the weights with their sha256."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from perception import (
    LightModel,
    LightPrediction,
    ModelConfig,
    Task,
    create_model,
    default_config,
    list_models,
    load_light_model,
    load_model,
    register_model,
    save_model,
)
from perception.errors import ModelError
from perception.weights import WEIGHTS_DIR, weights_paths


def _inputs(cfg: ModelConfig, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if cfg.task is Task.TRAFFIC_LIGHT:
        return rng.integers(0, 256, (n, 192, 256, 3), dtype=np.uint8)  # camera size, not input
    shape = (n, cfg.input_channels, cfg.input_height, cfg.input_width)
    return (rng.random(shape) < 0.2).astype(np.uint8) * 255


def test_shipped_models_are_registered() -> None:
    assert {"tl_evidential", "behaviour_resnext"} <= set(list_models())


# per-input classifiers; the bird's-eye model (a grid per frame) has its own forward test in
# tests/test_bev_model.py
CLASSIFIERS = [n for n in list_models() if default_config(n).task is not Task.BEV]


@pytest.mark.parametrize("name", CLASSIFIERS)
def test_forward(name: str) -> None:
    torch.manual_seed(0)
    model = create_model(name)
    cfg = model.config
    # a random init gives no evidence at all; nudge the head so the checks see real values
    model.net.head.bias.data = torch.linspace(0.5, 3.0, cfg.n_classes)  # type: ignore[union-attr]
    pred = model.predict(_inputs(cfg, 5), batch=2)  # batch 2: exercises a ragged last batch
    c = cfg.n_classes
    assert pred.alpha.shape == (5, c) and pred.prob.shape == (5, c)
    assert pred.label.shape == pred.aleatoric.shape == pred.epistemic.shape == (5,)
    assert (pred.alpha >= 1.0).all()
    assert np.allclose(pred.prob.sum(axis=1), 1.0, atol=1e-5)
    assert ((pred.aleatoric >= -1.0) & (pred.aleatoric <= -1.0 / c + 1e-6)).all()
    assert ((pred.epistemic > 0.0) & (pred.epistemic <= 1.0 + 1e-6)).all()
    assert np.array_equal(pred.label, pred.prob.argmax(axis=1))
    assert len(pred.label_names) == c


def test_light_prediction_has_prob_red() -> None:
    torch.manual_seed(0)
    model = create_model("tl_evidential")
    pred = model.predict(_inputs(model.config, 3))
    assert isinstance(pred, LightPrediction)
    red = model.config.label_names.index("red")
    assert np.array_equal(pred.prob_red, pred.prob[:, red])
    assert np.array_equal(pred.is_red, pred.label == red)


def test_empty_input_gives_empty_prediction() -> None:
    model = create_model("tl_evidential")
    pred = model.predict(np.zeros((0, 192, 256, 3), dtype=np.uint8))
    assert len(pred) == 0 and pred.alpha.shape == (0, 2)


def test_wrong_input_shape_names_the_model() -> None:
    with pytest.raises(ModelError, match="tl_evidential"):
        create_model("tl_evidential").predict(np.zeros((2, 8, 8), dtype=np.uint8))
    with pytest.raises(ModelError, match="behaviour_resnext"):
        create_model("behaviour_resnext").predict(np.zeros((2, 1, 64, 64), dtype=np.uint8))


def test_duplicate_registration_is_rejected() -> None:
    with pytest.raises(ModelError, match="duplicate"):
        register_model(default_config("tl_evidential"))(lambda cfg: nn.Identity())


def test_unknown_model() -> None:
    with pytest.raises(ModelError, match="unknown model 'nope'"):
        load_model("nope")


def _saved(tmp_path: Path) -> LightModel:
    torch.manual_seed(1)
    model = create_model("tl_evidential")
    assert isinstance(model, LightModel)
    save_model(model, tmp_path, training_command="test", metrics={"accuracy": 0.5})
    return model


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    model = _saved(tmp_path)
    loaded = load_light_model("tl_evidential", tmp_path)
    x = _inputs(model.config, 4)
    assert np.allclose(model.predict(x).alpha, loaded.predict(x).alpha)
    cfg = json.loads((tmp_path / "tl_evidential.json").read_text())
    assert cfg["training_command"] == "test" and len(cfg["weights_sha256"]) == 64
    assert loaded.config.metrics == {"accuracy": 0.5}


def test_sha256_mismatch_names_the_file(tmp_path: Path) -> None:
    _saved(tmp_path)
    _, pt = weights_paths("tl_evidential", tmp_path)
    data = bytearray(pt.read_bytes())
    data[len(data) // 2] ^= 0xFF
    pt.write_bytes(bytes(data))
    with pytest.raises(ModelError, match=r"tl_evidential\.pt.*sha256"):
        load_model("tl_evidential", tmp_path)


def test_missing_weights_name_the_file(tmp_path: Path) -> None:
    _saved(tmp_path)
    weights_paths("tl_evidential", tmp_path)[1].unlink()
    with pytest.raises(ModelError, match=r"tl_evidential\.pt: weights file not found"):
        load_model("tl_evidential", tmp_path)


def test_missing_config_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"tl_evidential\.json: model config not found"):
        load_model("tl_evidential", tmp_path)


def test_config_unknown_key_is_an_error(tmp_path: Path) -> None:
    _saved(tmp_path)
    path = tmp_path / "tl_evidential.json"
    data = json.loads(path.read_text())
    data["colour_space"] = "rgb"
    path.write_text(json.dumps(data))
    with pytest.raises(ModelError, match="unknown key 'colour_space'"):
        load_model("tl_evidential", tmp_path)


def test_weights_that_do_not_fit_the_config(tmp_path: Path) -> None:
    _saved(tmp_path)
    path = tmp_path / "tl_evidential.json"
    data = json.loads(path.read_text())
    data["arch"]["width"] = 8
    path.write_text(json.dumps(data))
    with pytest.raises(ModelError, match="do not fit"):
        load_model("tl_evidential", tmp_path)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_pickled_object_is_refused(tmp_path: Path) -> None:
    # weights_only=True: a file holding arbitrary Python objects must not load
    import hashlib
    import pickle

    _saved(tmp_path)
    _, pt = weights_paths("tl_evidential", tmp_path)
    pt.write_bytes(pickle.dumps(Path("x")))
    path = tmp_path / "tl_evidential.json"
    data = json.loads(path.read_text())
    data["weights_sha256"] = hashlib.sha256(pt.read_bytes()).hexdigest()
    path.write_text(json.dumps(data))
    with pytest.raises(ModelError, match=r"tl_evidential\.pt") as caught:
        load_model("tl_evidential", tmp_path)
    # one line, the loader's reason without torch's page of advice
    assert "\n" not in str(caught.value)
    assert "refused by the weights-only loader: Unsupported" in str(caught.value)


@pytest.mark.parametrize("name", CLASSIFIERS)
def test_shipped_weights_load_and_are_small(name: str) -> None:
    json_path, pt = weights_paths(name, WEIGHTS_DIR)
    if not json_path.exists():
        pytest.skip(f"{name}: no weights shipped in perception/weights/")
    assert pt.stat().st_size < 4_000_000
    model = load_model(name)
    assert model.config.weights_sha256 and model.config.training_command
    pred = model.predict(_inputs(model.config, 2))
    assert (pred.alpha >= 1.0).all()


def test_the_package_imports_lazily_and_exports_what_it_lists() -> None:
    import subprocess
    import sys

    import perception

    assert sorted(perception.__all__) == sorted(perception._WHERE)
    for name in perception.__all__:
        assert getattr(perception, name) is not None
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = perception.no_such_name  # type: ignore[attr-defined]
    code = (
        "import sys\n"
        "import perception, perception.errors, perception.train_config\n"
        "assert 'torch' not in sys.modules\n"
        "from perception.registry import list_models\n"  # registers the zoo on first use
        "assert list_models() == ['behaviour_resnext', 'bev_lss', 'tl_evidential'], list_models()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
