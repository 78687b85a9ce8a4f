"""audit/train.py: labels from ground truth, and `audit train` end to end on a tiny bag."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from audit.datasets import behaviour_samples, light_dataset, red_labels
from audit.errors import ConfigError, IngestError
from audit.ingest.tables import DEFAULT_TOPICS, LogTables, Role
from audit.train import run_train, train_command
from audit.train_args import add_train_arguments
from perception import ModelError, calibrated_threshold, default_config, load_light_model
from perception.raster import RASTER_CHANNELS, RasterSpec
from tests.bagfactory import BagSpec, write_bag

TRUTH = DEFAULT_TOPICS[Role.TRUTH_LIGHT]
RED, GREEN, UNKNOWN = 0, 2, 4


def _truth(frames: int) -> list[tuple[bool, int, int] | None]:
    out: list[tuple[bool, int, int] | None] = []
    for i in range(frames):
        if i < frames // 2:
            out.append((True, 7, RED))
        elif i < 3 * frames // 4:
            out.append((True, 7, GREEN))
        else:
            out.append((False, 0, UNKNOWN))
    return out


def _bag(tmp_path: Path, name: str, frames: int = 16, truth: bool = True) -> Path:
    spec = BagSpec(
        frames=frames,
        camera="bgr8",
        image_size=(64, 48),
        light_claims={TRUTH: _truth(frames)} if truth else {},
    )
    return write_bag(tmp_path / name, spec, "ros1")


def test_red_labels_need_a_light_and_red() -> None:
    truth = pd.DataFrame(
        {
            "frame": [0, 1, 2, 3],
            "has_light": [True, True, False, True],
            "state": ["red", "green", "red", "yellow"],
        }
    )
    assert red_labels(truth, np.array([0, 1, 2, 3, 9])).tolist() == [1, 0, 0, 0, -1]
    assert red_labels(None, np.array([0, 1])).tolist() == [-1, -1]


def test_light_dataset_from_a_bag(tmp_path: Path) -> None:
    bag = _bag(tmp_path, "a")
    data = light_dataset([bag], default_config("tl_evidential"))
    cfg = default_config("tl_evidential")
    assert data.inputs.shape == (16, cfg.input_height, cfg.input_width, 3)
    assert data.labels.tolist() == [1] * 8 + [0] * 8
    assert data.bags == (bag.name,)
    assert data.governed is not None
    assert data.governed.tolist() == [True] * 12 + [False] * 4  # the last quarter has no light
    every_other = light_dataset([bag], cfg, stride=2)
    assert every_other.labels.tolist() == [1] * 4 + [0] * 4


def test_a_bag_without_ground_truth_is_an_error(tmp_path: Path) -> None:
    bag = _bag(tmp_path, "b", truth=False)
    with pytest.raises(IngestError, match="ground_truth"):
        light_dataset([bag], default_config("tl_evidential"))


def test_train_cli_glue_writes_weights_that_load(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bags = [_bag(tmp_path, "c"), _bag(tmp_path, "d")]
    out = tmp_path / "weights"
    parser = argparse.ArgumentParser()
    add_train_arguments(parser)
    argv = ["tl_evidential", "--bags", *map(str, bags), "--out", str(out)]
    # one thread: on a loaded shared CPU two threads wait on each other at every op
    args = parser.parse_args([*argv, "--epochs", "1", "--batch", "8", "--threads", "1"])
    assert run_train(args) == 0
    model = load_light_model("tl_evidential", out)
    meta = json.loads((out / "tl_evidential.json").read_text())
    assert "audit train tl_evidential --bags" in meta["training_command"]
    assert "--epochs 1" in meta["training_command"]
    assert meta["metrics"]["bags"] == [b.name for b in bags]
    assert meta["metrics"]["n_train"] + meta["metrics"]["n_val"] == 32
    assert model.predict(np.zeros((2, 48, 64, 3), dtype=np.uint8)).prob_red.shape == (2,)
    printed = capsys.readouterr().out
    assert "validation accuracy" in printed and "tl_evidential.density.npz" in printed
    assert "held-out governed frames, 0.95 quantile: aleatoric" in printed
    # the uncertainty calibration: percentiles over the held-out frames a light governs
    calib = meta["metrics"]["calibration"]
    assert 0 < calib["frames"] <= meta["metrics"]["n_val"]
    for kind in ("aleatoric", "epistemic"):
        values = calib[kind]
        assert len(values) == 101 and values == sorted(values)
    assert -1.0 <= calib["aleatoric"][0] <= calib["aleatoric"][100] <= -0.5
    assert calibrated_threshold(model.config, "aleatoric", 0.0) == calib["aleatoric"][0]
    assert calibrated_threshold(model.config, "epistemic", 1.0) == calib["epistemic"][100]
    # the feature density of the training split, beside the weights and checked on load
    entry = meta["metrics"]["density"]
    assert (out / entry["file"]).is_file() and len(entry["sha256"]) == 64
    assert model.density is not None
    assert len(calib["distance"]) == 101 and calib["distance"] == sorted(calib["distance"])
    assert np.isfinite(model.predict(np.zeros((2, 48, 64, 3), dtype=np.uint8)).distance).all()
    # these synthetic logs carry no light layout, so no governing light: no temporal bar, said
    assert "temporal" not in calib and "no temporal calibration" in printed
    with pytest.raises(ModelError, match="calibration"):
        calibrated_threshold(model.config, "temporal", 0.95)


def test_train_without_bags_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="--bags"):
        train_command("tl_evidential", [])


def _tables_with_one_car(frames: int = 10) -> LogTables:
    stamps = np.arange(frames, dtype=np.int64) * 100_000_000
    ego = pd.DataFrame(
        {
            "frame": np.arange(frames),
            "stamp_ns": stamps,
            "x_m": np.arange(frames) * 1.0,
            "y_m": 0.0,
            "yaw_rad": 0.0,
            "speed_mps": 10.0,
        }
    )
    car = pd.DataFrame(
        {
            "frame": np.arange(frames),
            "stamp_ns": stamps,
            "track_id": 5,
            "classification": 6,
            "x_m": 30.0,
            "y_m": np.arange(frames) * 1.0,  # heading north
            "yaw_rad": np.pi / 2,
            "speed_mps": 10.0,
            "length_m": 4.5,
            "width_m": 1.8,
        }
    )
    junctions = pd.DataFrame(
        {
            "junction_id": [1],
            "signalized": [True],
            "polygon": [np.array([[25.0, 0.0], [35.0, 0.0], [35.0, 10.0], [25.0, 10.0]])],
        }
    )
    empty = pd.DataFrame()
    return LogTables(
        bag="t", path="t.bag", ego=ego, ego_id=None, objects=car, object_claims={},
        light_claims={}, lights=empty, governing=empty, junctions=junctions,
        junctions_approximated=False, camera=None, truth_light=None, truth_objects=None,
    )  # fmt: skip


def test_behaviour_samples_are_centred_on_the_event_vehicle() -> None:
    tables = _tables_with_one_car()
    events = pd.DataFrame(
        {
            "event_id": [0, 1],
            "track_id": [5, 5],
            "behaviour": ["turn_left", "stop"],  # stop is not one of the model's classes
            "first_frame": [2, 7],
            "last_frame": [6, 9],
        }
    )
    spec = RasterSpec()
    rasters, labels, groups = behaviour_samples(tables, events, spec)
    names = default_config("behaviour_resnext").label_names
    assert rasters.shape == (5, len(RASTER_CHANNELS), 64, 64)  # frames 2..6 of the one event
    assert labels.tolist() == [names.index("turn_left")] * 5 and groups.tolist() == [0] * 5
    own = rasters[:, RASTER_CHANNELS.index("self")]
    rows, cols = np.nonzero(own[0])
    assert abs(rows.mean() - 32) < 1 and abs(cols.mean() - 32) < 1
    # the ego stays over 20 m west of the car: outside the 32 m raster
    assert not rasters[:, RASTER_CHANNELS.index("others")].any()
    assert rasters[:, RASTER_CHANNELS.index("trail")].any()
    assert rasters[:, RASTER_CHANNELS.index("road")].any()


def test_behaviour_labels_come_from_the_answer_key_where_a_log_has_one(tmp_path: Path) -> None:
    import shutil

    from audit.datasets import behaviour_events as _behaviour_events
    from audit.ingest import read_log
    from audit.sim.truth import TruthEvent, behaviours_path, write_behaviours
    from datalog.vocab import Behaviour

    bag = tmp_path / "town.bag"
    shutil.copy(Path(__file__).parents[1] / "sample_bags" / "town_grid_100.bag", bag)
    tables = read_log(bag, {})
    events, origin = _behaviour_events(bag, tables, "auto", None)
    assert origin == "trajectory events" and len(events) > 0
    with pytest.raises(ConfigError, match=r"town\.behaviours\.csv beside the log"):
        _behaviour_events(bag, tables, "truth", None)
    key = [TruthEvent(-1, Behaviour.TURN_LEFT, 3, 9), TruthEvent(-1, Behaviour.LANE_FOLLOW, 10, 40)]
    write_behaviours(behaviours_path(bag), key)
    events, origin = _behaviour_events(bag, tables, "auto", None)
    assert origin == "town.behaviours.csv"
    assert events["behaviour"].tolist() == ["turn_left", "lane_follow"]
    assert events["event_id"].tolist() == [0, 1]
    assert _behaviour_events(bag, tables, "trajectory", None)[1] == "trajectory events"
    spec = RasterSpec(64, 0.5)
    _x, y, groups = behaviour_samples(tables, events, spec)
    names = default_config("behaviour_resnext").label_names
    assert {names[i] for i in y} == {"turn_left", "lane_follow"} and set(groups) == {0, 1}
