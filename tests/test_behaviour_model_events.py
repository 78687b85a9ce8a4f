"""model_events: the behaviour model's events have build_events' layout and cover its tracks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pytest

from audit.config import AuditConfig
from audit.ingest import read_log
from audit.ingest.tables import DEFAULT_TOPICS, LogTables
from audit.signals import EVENT_COLUMNS, build_events
from audit.signals.model_events import model_events
from datalog.vocab import Behaviour


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> LogTables:
    pytest.importorskip("libsumo")
    from audit.sim import SimConfig, simulate

    cfg = SimConfig(
        vehicles=50,
        duration_s=15.0,
        seed=405,
        warmup_s=5.0,
        camera=False,
        flip_rate_per_min=0.0,
        out=tmp_path_factory.mktemp("model_events") / "m.bag",
    )
    return read_log(simulate(cfg)[0], DEFAULT_TOPICS)


def _check_layout(events: pd.DataFrame, reference: pd.DataFrame, tables: LogTables) -> None:
    assert tuple(events.columns) == EVENT_COLUMNS
    assert dict(events.dtypes) == dict(reference.dtypes)
    assert set(events["behaviour"]) <= {b.value for b in Behaviour}
    assert (events["first_frame"] >= 0).all() and (events["last_frame"] < tables.n_frames).all()
    assert (events["first_frame"] <= events["last_frame"]).all()
    assert (events["event_id"].to_numpy() == np.arange(len(events))).all()
    # the same tracks over the same frame spans as the trajectory events
    span = events.groupby("track_id").agg(a=("first_frame", "min"), b=("last_frame", "max"))
    ref = reference.groupby("track_id").agg(a=("first_frame", "min"), b=("last_frame", "max"))
    pd.testing.assert_frame_equal(span, ref)


def test_real_model_events_have_the_event_layout(tables: LogTables) -> None:
    from perception import load_behaviour_model

    cfg = AuditConfig()
    events = model_events(tables, cfg, load_behaviour_model(cfg.perception.behaviour_model))
    reference = build_events(tables, cfg.signals)
    _check_layout(events, reference, tables)
    assert events["is_ego"].any()
    # stops come from the trajectory, so they match build_events' stops outside junctions
    stops = events[events["behaviour"] == "stop"]
    ref_stops = reference[reference["behaviour"] == "stop"]
    assert len(stops) == len(ref_stops)


@dataclass(frozen=True)
class _Cfg:
    label_names: tuple[str, ...]
    input_channels: int = 4
    input_height: int = 64
    input_width: int = 64
    arch: dict[str, float] = field(default_factory=lambda: {"resolution_m": 0.5})

    @property
    def n_classes(self) -> int:
        return len(self.label_names)


@dataclass(frozen=True)
class _Pred:
    prob: np.ndarray


class _Always:
    """A stand-in model that always says one class, and counts what it is shown."""

    def __init__(self, label: str) -> None:
        names = ("change_lane_left", "change_lane_right", "turn_left", "turn_right")
        self.config = _Cfg((*names, "straight", "lane_follow"))
        self.index = self.config.label_names.index(label)
        self.shown = 0

    def predict(self, rasters: np.ndarray, batch: int = 64) -> _Pred:
        assert rasters.shape[1:] == (4, 64, 64) and rasters.dtype == np.uint8
        assert rasters[:, 2].any(axis=(1, 2)).all()  # every raster shows its own vehicle
        self.shown += len(rasters)
        prob = np.full((len(rasters), 6), 0.01, dtype=np.float32)
        prob[:, self.index] = 0.95
        return _Pred(prob)


def test_predicted_class_fills_every_non_stop_row(tables: LogTables) -> None:
    cfg = AuditConfig()
    fake = _Always("turn_right")
    events = model_events(tables, cfg, fake, every_frames=10)  # type: ignore[arg-type]
    _check_layout(events, build_events(tables, cfg.signals), tables)
    assert set(events["behaviour"]) <= {"turn_right", "stop"}
    assert (events["behaviour"] == "turn_right").any()
    rows = len(tables.objects[tables.objects["classification"].isin([5, 6, 7, 8, 9])])
    # about one raster per 10 frames per track (plus one per short segment)
    assert rows / 10 * 0.8 <= fake.shown <= (rows + tables.n_frames) / 10 * 1.5


def test_rejects_bad_sampling(tables: LogTables) -> None:
    with pytest.raises(ValueError, match="every_frames"):
        model_events(tables, AuditConfig(), _Always("straight"), every_frames=0)  # type: ignore[arg-type]
