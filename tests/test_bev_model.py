"""The bird's-eye model (perception.bev*): the splat geometry, a forward pass of the shipped
weights, boxes from the grid, the uncertainty ahead, the loss, and a log without the rig."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from audit.bev import OFFLINE_OBJECTS_SOURCE, add_offline_objects
from audit.ingest import read_log
from audit.ingest.tables import DEFAULT_TOPICS
from perception import create_model, default_config, load_model
from perception.bev import (
    BEV_LABELS,
    BevModel,
    ahead_mask,
    rig_of,
    uncertainty_ahead,
    vehicle_boxes,
)
from perception.bev_net import BevGeometry, RigCamera, frustum_cells
from perception.bev_train import THRESHOLD_KEY, evidential_grid_loss, iou_per_class

SAMPLES = Path(__file__).resolve().parents[1] / "sample_bags"


def test_a_ground_point_ahead_splats_into_the_cell_ahead() -> None:
    cam = RigCamera(0.0, 64.0, 64.0, 48.0, 1.8)
    geo = BevGeometry(96, 128, 2.0, 50.0, 16, 200, 0.5, stride=8)
    idx, ok = frustum_cells([cam], geo)
    d = geo.depths().numpy()
    # the feature pixel whose ray meets the ground about 20 m ahead: centre column, the row
    # where v - cy = f * h / 20
    row = int((48.0 + 64.0 * 1.8 / 20.0) // 8)
    col = 64 // 8
    k = int(np.argmin(np.abs(d - 20.0)))
    assert ok[0, k, row, col]
    cell = int(idx[0, k, row, col])
    n = geo.splat_cells
    fwd = n * 1.0 / 2 - (cell // n + 0.5) * 1.0
    left = n * 1.0 / 2 - (cell % n + 0.5) * 1.0
    assert abs(left) <= 1.5
    assert 12.0 <= fwd <= 30.0
    # a camera looking back puts the same pixel behind the ego
    back = RigCamera(math.pi, 64.0, 64.0, 48.0, 1.8)
    idx_b, _ = frustum_cells([back], geo)
    assert n * 1.0 / 2 - (int(idx_b[0, k, row, col]) // n + 0.5) < -10.0


def test_shipped_weights_forward() -> None:
    from perception.weights import weights_paths

    assert weights_paths("bev_lss")[1].stat().st_size < 4_000_000
    model = load_model("bev_lss")  # sha256 checked, weights_only=True
    assert isinstance(model, BevModel)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (2, 6, 96, 128, 3), dtype=np.uint8)
    pred = model.predict(images, batch=2)
    assert pred.alpha.shape == (2, 4, 200, 200)
    assert pred.label.shape == pred.epistemic.shape == (2, 200, 200)
    assert float(pred.alpha.min()) >= 1.0
    assert 0.0 < float(pred.epistemic.min()) <= float(pred.epistemic.max()) <= 1.0
    assert pred.label_names == BEV_LABELS
    assert int(pred.label.max()) < 4
    entry = model.config.metrics[THRESHOLD_KEY]
    assert 0.0 < entry["value"] <= 1.0  # the static threshold travels with the weights


def test_fresh_model_rejects_images_of_another_rig() -> None:
    model = create_model("bev_lss")
    with pytest.raises(Exception, match="expected uint8 BGR images"):
        model.predict(np.zeros((1, 5, 96, 128, 3), np.uint8))


def test_vehicle_cells_become_a_box_in_the_ego_frame() -> None:
    label = np.zeros((200, 200), np.uint8)
    # 4.5 m x 2 m block 20 m ahead and 3.5 m to the right: rows 51..59, cols 107..110
    label[51:60, 107:111] = 3
    (box,) = vehicle_boxes(label, 0.5, vehicle=3)
    assert box.fwd_m == pytest.approx(50 - 55.5 * 0.5, abs=0.3)
    assert box.left_m == pytest.approx(50 - 109.0 * 0.5, abs=0.3)
    assert box.length_m == pytest.approx(4.5, abs=0.6)
    assert box.width_m == pytest.approx(2.0, abs=0.6)
    assert abs(box.yaw_rad) < 0.2  # along the ego's heading
    assert vehicle_boxes(label, 0.5, vehicle=2) == []


def test_uncertainty_ahead_is_the_mean_over_the_ego_lane() -> None:
    mask = ahead_mask(200, 0.5)
    epi = np.full((1, 200, 200), 0.1, np.float32)
    epi[0][mask] = 0.9
    assert uncertainty_ahead(epi, 0.5)[0] == pytest.approx(0.9)
    assert not mask[100:].any()  # nothing behind the ego


def test_loss_prefers_evidence_for_the_true_class() -> None:
    target = torch.zeros(1, 4, 4, dtype=torch.long)
    target[0, 0, 0] = 3
    good = torch.ones(1, 4, 4, 4)
    good[:, 0] += 20.0
    good[0, :, 0, 0] = 1.0
    good[0, 3, 0, 0] = 21.0
    bad = torch.ones(1, 4, 4, 4)
    bad[:, 2] += 20.0
    w = torch.ones(4)
    assert evidential_grid_loss(good, target, w, 1.0) < evidential_grid_loss(bad, target, w, 1.0)
    truth = np.array([[0, 3], [3, 3]])
    assert iou_per_class(truth, np.array([[0, 3], [0, 3]]), BEV_LABELS)["vehicle"] == 2 / 3


def test_rig_of_the_shipped_config_is_the_papers() -> None:
    yaws = sorted(round(math.degrees(c.yaw_rad)) for c in rig_of(default_config("bev_lss")))
    assert yaws == [-120, -60, 0, 60, 120, 180]


def test_a_log_without_the_rig_loses_only_the_offline_objects_stream(tmp_path: Path) -> None:
    bag = SAMPLES / "obstacle_vehicle.bag"
    tables = read_log(bag, DEFAULT_TOPICS)
    # a weights folder with no bird's-eye model at all: the rig is looked for first
    out, gate, run = add_offline_objects(tables, bag, "bev_lss", tmp_path, 8)
    assert gate is None and run is None
    assert OFFLINE_OBJECTS_SOURCE not in out.object_claims
    assert set(out.object_claims) == set(tables.object_claims)
    (warning,) = [w for w in out.warnings if w not in tables.warnings]
    assert OFFLINE_OBJECTS_SOURCE in warning and "rgb_surround_" in warning


@pytest.mark.slow
def test_training_on_a_tiny_surround_log(tmp_path: Path) -> None:
    """12 s: two 100-frame blocks, so one can be held out."""
    pytest.importorskip("libsumo")
    from audit.bev import train_bev_command
    from audit.sim import SimConfig, simulate
    from perception.train_config import TrainConfig

    cfg = SimConfig(
        scenario="obstacle",
        vehicles=40,
        duration_s=12.0,
        seed=31,
        warmup_s=3.0,
        out=tmp_path / "tiny.bag",
        camera=False,
        surround=True,
    )
    bag = simulate(cfg)[0]
    report = train_bev_command(
        "bev_lss",
        [bag],
        tmp_path / "w",
        TrainConfig(epochs=1, batch=4, threads=1),
        stride=4,
        say=None,
    )
    assert report.n_train > 0 and report.n_val > 0
    model = load_model("bev_lss", tmp_path / "w")
    assert isinstance(model, BevModel)
    assert 0.0 < model.config.metrics[THRESHOLD_KEY]["value"] <= 1.0
