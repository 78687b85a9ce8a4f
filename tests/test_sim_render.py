"""audit/sim/render.py: each camera condition degrades the same scene, deterministically."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from audit.sim.config import WEATHERS
from audit.sim.render import NOISE_SIGMA, Renderer
from audit.sim.world import RED, Frame

FRAME = Frame(
    stamp_ns=0,
    ego_x_m=0.0,
    ego_y_m=0.0,
    ego_yaw_rad=0.0,
    ego_speed_mps=0.0,
    ego_road="e0",
    objects=(),
    has_light=False,
    light_id=0,
    light_state=RED,
    stop_dist_m=float("nan"),
    view_light=None,
    light_states=(),
)


def _picture(weather: str, seed: int = 3) -> np.ndarray:
    jpeg = Renderer(256, 192, weather, seed, 95).render(7, FRAME, 2)
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    return img.astype(np.float64)


@pytest.mark.parametrize("weather", WEATHERS)
def test_same_seed_same_picture(weather: str) -> None:
    assert np.array_equal(_picture(weather), _picture(weather))


def test_every_condition_changes_the_clear_picture() -> None:
    clear = _picture("clear")
    for weather in WEATHERS:
        if weather != "clear":
            assert np.abs(_picture(weather) - clear).mean() > 10.0, weather


def test_noise_is_zero_mean_sensor_noise_on_the_clear_picture() -> None:
    clear, noisy = _picture("clear"), _picture("noise")
    diff = noisy - clear
    assert abs(diff.mean()) < 5.0  # same scene, same exposure
    assert 0.5 * NOISE_SIGMA < diff.std() < 1.2 * NOISE_SIGMA  # clipping and JPEG shave it
