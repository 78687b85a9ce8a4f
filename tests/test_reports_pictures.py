"""Pictures that show the argument (issue 15, item 5): the frame that carries the
contradiction, a caption, trails and headings, witnesses and cluster members, animals and
obstacles as what they are, the estimated obstacle, and a clip of the seconds around it."""

from __future__ import annotations

import dataclasses
import io
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from audit.config import AuditConfig, config_from_mapping
from audit.run.pipeline import AuditResult, audit_bag, write_options
from datalog.findings import Finding
from datalog.vocab import Severity
from reports import write_reports
from reports.birdseye import KIND_COLOURS, ROLE_COLOURS, render_scene, scene_caption
from reports.clips import clip_bytes
from reports.model import BagReport, BoxKind, BoxRole, Scene, SceneBox

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_bags"


def _audit(tmp: Path, bag: str, cfg: AuditConfig | None = None) -> AuditResult:
    shutil.copy(SAMPLES / bag, tmp / bag)
    return audit_bag(tmp / bag, cfg or AuditConfig())


@pytest.fixture(scope="module")
def town_grid(tmp_path_factory: pytest.TempPathFactory) -> tuple[AuditResult, Path]:
    tmp = tmp_path_factory.mktemp("pictures")
    result = _audit(tmp, "town_grid_100.bag")
    write_reports(tmp / "out", result.report, options=write_options(AuditConfig()))
    return result, tmp / "out" / "town_grid_100"


def test_the_picture_is_the_frame_that_carries_the_contradiction(
    town_grid: tuple[AuditResult, Path],
) -> None:
    result, folder = town_grid
    finding = result.findings[0]
    assert (finding.first_frame, finding.last_frame) == (92, 111)
    scene = result.report.scenes[0]
    # the ego went on under the red claim: shown where it is at the line (4.3 m before it),
    # not at the finding's first frame, 29 m out
    assert scene.frame == 111
    assert scene.stop_line is not None
    assert "nearest the stop line (4.3 m before it)" in scene.why
    assert scene.time_s == pytest.approx(11.1)
    caption = scene_caption(0, finding, scene)
    assert caption[0] == "finding 0: traffic_light.red_contradicted on /labels/traffic_light"
    assert caption[1] == "frame 111, 11.1 s into the log: claimed red, inferred green"
    assert caption[2] == "light 8"
    # trails and the roads: the ego's last seconds, the road users' paths around the frame
    assert len(scene.ego_trail) > 10
    assert scene.traffic is not None and len(scene.traffic) > 100
    text = (folder / "report.md").read_text(encoding="utf-8")
    assert "The picture shows frame 111, 11.1 s into the log: the ego nearest the stop line" in text
    assert "Clip of the seconds around it: [img/finding_0.gif](img/finding_0.gif)" in text


def test_each_finding_has_a_small_clip_of_the_seconds_around_it(
    town_grid: tuple[AuditResult, Path],
) -> None:
    result, folder = town_grid
    for i, finding in enumerate(result.findings):
        clip = result.report.clips[i]
        frames = [s.frame for s in clip]
        assert frames[0] == max(finding.first_frame - 20, 0)  # 2 s before, at 10 Hz
        assert frames[-1] >= finding.last_frame
        assert result.report.scenes[i].frame in frames
        gif = folder / f"img/finding_{i}.gif"
        with Image.open(gif) as img:
            assert img.n_frames == len(clip) <= 36
        assert gif.stat().st_size < 400_000
    # the picture's own frame carries its caption in the clip as well
    assert 92 <= result.report.scenes[0].frame <= 111


def test_a_green_claim_under_an_inferred_red_shows_the_lead_standing(tmp_path: Path) -> None:
    cfg = dataclasses.replace(AuditConfig(), rules=("traffic_light",))
    result = _audit(tmp_path, "mixed_town.bag", cfg)
    finding = result.findings[0]
    assert finding.inferred == "red"
    scene = result.report.scenes[0]
    assert finding.first_frame <= scene.frame <= finding.last_frame
    assert "the lead standing" in scene.why
    lead = [b for b in scene.boxes if b.shown_role == BoxRole.WITNESS]
    assert [b.track_id for b in lead] == list(finding.evidence["lead_track_ids"])  # type: ignore[call-overload]
    assert lead[0].speed_mps < 0.5 and len(lead[0].trail) >= 2


def test_an_animal_is_drawn_as_an_animal_with_the_cluster_and_the_estimate(
    tmp_path: Path,
) -> None:
    cfg = dataclasses.replace(AuditConfig(), rules=("obstacle",))
    result = _audit(tmp_path, "obstacle_animal.mcap", cfg)
    (finding,) = result.findings
    scene = result.report.scenes[0]
    assert scene.obstacle_xy == (finding.obstacle_x_m, finding.obstacle_y_m)
    assert "of the swerving cluster's vehicles within 60 m" in scene.why
    kinds = {b.kind for b in scene.boxes}
    assert BoxKind.ANIMAL in kinds
    # the clip keeps one view (the ego's path, the estimate, the region), so it does not jump
    clip = result.report.clips[0]
    assert len({(s.centre_xy, s.view_half_m) for s in clip}) == 1
    assert all(s.obstacle_xy == scene.obstacle_xy for s in clip)
    members = {b.track_id for b in scene.boxes if b.shown_role == BoxRole.MEMBER}
    assert len(members) >= 2
    caption = scene_caption(0, finding, scene)
    assert caption[1].endswith("claimed no_obstacle, inferred obstacle")
    assert caption[2].startswith(f"estimated obstacle at x {finding.obstacle_x_m:.0f} m")
    img = render_scene(scene, 480, caption)
    for colour in (KIND_COLOURS[BoxKind.ANIMAL], ROLE_COLOURS[BoxRole.MEMBER], (200, 40, 200)):
        assert np.any(np.all(img == np.array(colour, dtype=np.uint8), axis=2)), colour


def _finding(**kw: object) -> Finding:
    base: dict[str, object] = {
        "bag": "b",
        "rule_id": "traffic_light.green_contradicted",
        "source": "/labels/traffic_light",
        "first_frame": 10,
        "last_frame": 19,
        "start_ns": 1_000_000_000,
        "end_ns": 1_900_000_000,
        "claimed": "green",
        "inferred": "red",
        "confidence": 0.9,
        "explanation": "x",
        "severity": Severity.WARNING,
        "light_id": "4",
    }
    base.update(kw)
    return Finding(**base)  # type: ignore[arg-type]


def _scene(frame: int, **kw: object) -> Scene:
    base: dict[str, object] = {
        "frame": frame,
        "stamp_ns": frame * 100_000_000,
        "ego_x_m": 0.0,
        "ego_y_m": 0.0,
        "ego_yaw_rad": 0.0,
        "time_s": frame / 10,
        "boxes": (
            SceneBox(1, 10.0, 0.0, 0.0, 4.5, 1.9, role=BoxRole.WITNESS, trail=((5.0, 0.0),)),
            SceneBox(2, 20.0, 10.0, 1.5, 4.5, 1.9, role=BoxRole.MEMBER),
            SceneBox(3, -10.0, 5.0, 0.0, 1.2, 0.5, BoxKind.ANIMAL),
            SceneBox(4, -20.0, -5.0, 0.0, 2.0, 2.0, BoxKind.OBSTACLE),
        ),
    }
    base.update(kw)
    return Scene(**base)  # type: ignore[arg-type]


def test_caption_says_when_a_clip_frame_lies_outside_the_finding() -> None:
    f = _finding()
    assert scene_caption(2, f, _scene(12, why="the lead standing"))[1:] == [
        "frame 12, 1.2 s into the log: claimed green, inferred red",
        "light 4",
        "shown: the lead standing",
    ]
    assert scene_caption(2, f, _scene(5))[1] == (
        "frame 5, 0.5 s into the log: before the finding (frames 10-19)"
    )
    assert "after the finding" in scene_caption(2, f, _scene(25))[1]


def test_every_kind_and_role_has_its_own_look() -> None:
    img = render_scene(_scene(12), 240, ["a caption"])
    assert img.shape == (240 + 24, 240, 3)
    for colour in (
        ROLE_COLOURS[BoxRole.WITNESS],
        ROLE_COLOURS[BoxRole.MEMBER],
        KIND_COLOURS[BoxKind.ANIMAL],
        KIND_COLOURS[BoxKind.OBSTACLE],
    ):
        assert np.any(np.all(img == np.array(colour, dtype=np.uint8), axis=2)), colour
    plain = render_scene(_scene(12, boxes=(SceneBox(1, 10.0, 0.0, 0.0, 4.5, 1.9),)), 240)
    assert not np.any(np.all(plain == np.array(ROLE_COLOURS[BoxRole.MEMBER], np.uint8), axis=2))


def test_a_clip_reads_back_frame_by_frame() -> None:
    frames = [np.full((40, 50, 3), v, dtype=np.uint8) for v in (0, 120, 250)]
    with Image.open(io.BytesIO(clip_bytes(frames, 0.2))) as img:
        back = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(img)]
        assert img.info["duration"] == 200 and img.info["loop"] == 0
    assert [f.shape for f in back] == [(40, 50, 3)] * 3
    assert [int(f[0, 0, 0]) for f in back] == [0, 120, 250]  # a palette shared, no dithering


def _report() -> BagReport:
    f = _finding()
    clip = [_scene(k) for k in range(8, 22, 2)]
    return BagReport("b", "/logs/b.bag", (f,), (), {0: _scene(12)}, clips={0: clip})


def test_clips_can_be_switched_off(tmp_path: Path) -> None:
    off = config_from_mapping({"report": {"clips": False}})
    assert off.report.clips is False
    write_reports(tmp_path / "off", _report(), options=write_options(off))
    assert sorted(p.name for p in (tmp_path / "off" / "b" / "img").iterdir()) == ["finding_0.png"]
    assert "Clip of" not in (tmp_path / "off" / "b" / "report.md").read_text(encoding="utf-8")
    write_reports(tmp_path / "on", _report(), options=write_options(AuditConfig()))
    assert (tmp_path / "on" / "b" / "img" / "finding_0.gif").is_file()
