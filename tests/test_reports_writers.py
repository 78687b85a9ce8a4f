"""The report writers: files, exact header, markdown content, pictures, atomic replace."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

import reports.registry as registry
from datalog.findings import FINDING_COLUMNS, Finding, FrameVerdict
from datalog.vocab import Severity
from reports import (
    FRAME_COLUMNS,
    BagReport,
    BoxKind,
    ReportError,
    Scene,
    SceneBox,
    WriteOptions,
    list_writers,
    load,
    register_writer,
    summary_counts,
    write_reports,
)
from reports.birdseye import render_scene


def _finding(i: int, rule: str = "traffic_light.red_by_stopped_lead", **kw: object) -> Finding:
    base: dict[str, object] = {
        "bag": "town01",
        "rule_id": rule,
        "source": "/labels/traffic_light",
        "first_frame": 10 * i,
        "last_frame": 10 * i + 4,
        "start_ns": 1_000_000_000 * i,
        "end_ns": 1_000_000_000 * i + 400_000_000,
        "claimed": "green",
        "inferred": "red",
        "confidence": 0.5 + i / 100,
        "explanation": f"Lead vehicle {i} stands 2.{i} m before the stop line: the light is red.",
        "severity": Severity.WARNING,
        "chain": ("lead_stopped", "no_blocker"),
        "evidence": {"lead": i, "dist_cm": 200 + i},
    }
    base.update(kw)
    return Finding(**base)  # type: ignore[arg-type]


def _scene(frame: int) -> Scene:
    return Scene(
        frame=frame,
        stamp_ns=frame * 100_000_000,
        ego_x_m=100.0,
        ego_y_m=-50.0,
        ego_yaw_rad=0.5,
        boxes=(
            SceneBox(7, 110.0, -45.0, 0.5, 4.5, 1.9, BoxKind.VEHICLE, highlighted=True),
            SceneBox(8, 90.0, -40.0, 2.0, 0.6, 0.6, BoxKind.PEDESTRIAN),
            SceneBox(9, 130.0, -40.0, 0.5, 4.5, 1.9, BoxKind.MISSING),
        ),
        junctions=(np.array([[120.0, -60.0], [140.0, -60.0], [140.0, -30.0], [120.0, -30.0]]),),
        stop_line=((118.0, -55.0), (118.0, -45.0)),
        region=np.array([[105.0, -56.0], [150.0, -56.0], [150.0, -44.0], [105.0, -44.0]]),
    )


def _report(n: int = 3, bag: str = "town01", with_scenes: bool = True) -> BagReport:
    findings = [_finding(i, bag=bag) for i in range(n)]
    verdicts = [
        FrameVerdict(f, f * 100_000_000, "/labels/traffic_light", "green", "red", "red")
        for f in range(5)
    ]
    coverage = {
        "objects": {"topic": "/carla/objects", "present": True, "usable": True, "messages": 9},
        "camera": {"topic": "/cam/front", "present": False, "usable": False, "messages": 0},
        "ground_truth_objects": {"topic": "/gt/objects", "present": False, "usable": False},
    }
    summary = {**summary_counts(findings), "coverage": coverage, "frames_reasoned": 5}
    scenes = {i: _scene(f.first_frame) for i, f in enumerate(findings)} if with_scenes else {}
    return BagReport(bag, f"/logs/{bag}.bag", findings, verdicts, scenes, summary)


def _csv_rows(path: Path) -> list[list[str]]:
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.reader(fh))


def test_registry_lists_the_writers_and_rejects_duplicates() -> None:
    assert {"csv", "frames", "markdown", "json", "timeline"} <= set(list_writers())
    with pytest.raises(ValueError, match="duplicate"):
        register_writer("csv")(lambda folder, report, options: [])


def test_unknown_writer_is_a_report_error(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="nosuch"):
        write_reports(tmp_path, _report(), ["nosuch"])
    assert list(tmp_path.iterdir()) == []


def test_every_writer_produces_its_file(tmp_path: Path) -> None:
    paths = write_reports(tmp_path, _report())
    folder = tmp_path / "town01"
    names = {p.relative_to(folder).as_posix() for p in paths}
    expected = {"findings.csv", "frames.csv", "report.md", "summary.json", "timeline.mcap"}
    assert expected | {f"img/finding_{i}.png" for i in range(3)} == names
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["town01"]  # no temporaries left


def test_findings_csv_has_the_exact_header_and_one_row_per_incident(tmp_path: Path) -> None:
    report = _report(4)
    write_reports(tmp_path, report, ["csv"])
    rows = _csv_rows(tmp_path / "town01" / "findings.csv")
    assert tuple(rows[0]) == FINDING_COLUMNS
    assert len(rows) == 1 + len(report.findings)
    first = dict(zip(rows[0], rows[1]))
    assert first["chain"] == "lead_stopped > no_blocker"
    assert json.loads(first["evidence"]) == {"lead": 0, "dist_cm": 200}
    assert " " not in first["evidence"]  # compact JSON


def test_frames_csv_columns_and_values(tmp_path: Path) -> None:
    report = _report()
    write_reports(tmp_path, report, ["frames"])
    rows = _csv_rows(tmp_path / "town01" / "frames.csv")
    assert tuple(rows[0]) == FRAME_COLUMNS
    assert len(rows) == 1 + len(report.verdicts)
    assert rows[2][:6] == ["1", "100000000", "/labels/traffic_light", "green", "red", "red"]
    assert rows[2][6:] == ["", "1", "", "", "", ""]  # the optional columns: not given here


def test_summary_json_is_the_summary(tmp_path: Path) -> None:
    report = _report()
    write_reports(tmp_path, report, ["json"])
    data = json.loads((tmp_path / "town01" / "summary.json").read_text(encoding="utf-8"))
    assert data["findings"] == 3
    assert data["by_rule_source"][0]["frames"] == 15
    assert data["coverage"]["camera"]["usable"] is False


def test_markdown_explains_every_incident_and_links_existing_pictures(tmp_path: Path) -> None:
    report = _report(3)
    write_reports(tmp_path, report, ["markdown"])
    folder = tmp_path / "town01"
    text = (folder / "report.md").read_text(encoding="utf-8")
    for f in report.findings:
        assert f.explanation in text
        assert f"{f.first_frame}–{f.last_frame}" in text
    links = [line.split("](")[1].rstrip(")") for line in text.splitlines() if "![" in line]
    assert len(links) == 3
    assert all((folder / link).is_file() for link in links)
    assert "| traffic_light.red_by_stopped_lead | /labels/traffic_light | 3 | 15 |" in text
    evidence_line = next(line for line in text.splitlines() if line.startswith("Missing evidence"))
    assert "camera (/cam/front: not in log)" in evidence_line
    assert "ground_truth_objects" not in evidence_line  # evaluation only, said apart
    assert any(
        line.startswith("Ground truth not in this log") and "/gt/objects" in line
        for line in text.splitlines()
    )


def test_markdown_caps_pictures_and_says_so(tmp_path: Path) -> None:
    write_reports(tmp_path, _report(4), ["markdown"], options=WriteOptions(max_pictures=2))
    folder = tmp_path / "town01"
    assert sorted(p.name for p in (folder / "img").iterdir()) == [
        "finding_0.png",
        "finding_1.png",
    ]
    text = (folder / "report.md").read_text(encoding="utf-8")
    assert "capped at 2: 2 of 4" in text
    assert text.count("![") == 2
    assert text.count("picture cap was reached") == 2


def test_cap_is_said_when_the_pipeline_gave_scenes_only_up_to_the_cap(tmp_path: Path) -> None:
    full = _report(3)
    report = BagReport(full.bag, full.path, full.findings, full.verdicts, {0: full.scenes[0]})
    write_reports(tmp_path, report, ["markdown"], options=WriteOptions(max_pictures=1))
    text = (tmp_path / "town01" / "report.md").read_text(encoding="utf-8")
    assert "capped at 1: 1 of 3" in text


def test_markdown_without_findings_says_none(tmp_path: Path) -> None:
    write_reports(tmp_path, _report(0), ["markdown", "csv"])
    text = (tmp_path / "town01" / "report.md").read_text(encoding="utf-8")
    assert "No rule fired" in text
    assert len(load(tmp_path / "town01")) == 0


def test_picture_shows_the_witness_highlight() -> None:
    img = render_scene(_scene(0), size_px=240)
    assert img.shape == (240, 240, 3) and img.dtype == np.uint8
    witness_bgr = np.array([0, 215, 255], dtype=np.uint8)
    assert np.any(np.all(img == witness_bgr, axis=2))
    plain = render_scene(
        Scene(0, 0, 0.0, 0.0, 0.0, boxes=(SceneBox(1, 5.0, 0.0, 0.0, 4.0, 2.0),)), size_px=240
    )
    assert not np.any(np.all(plain == witness_bgr, axis=2))


def test_rewrite_replaces_the_previous_folder(tmp_path: Path) -> None:
    write_reports(tmp_path, _report(3))
    write_reports(tmp_path, _report(1))
    folder = tmp_path / "town01"
    assert len(load(folder)) == 1
    assert sorted(p.name for p in (folder / "img").iterdir()) == ["finding_0.png"]


def test_failing_writer_leaves_the_old_folder_intact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_reports(tmp_path, _report(3))
    folder = tmp_path / "town01"
    before = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}

    def half_then_fail(out: Path, report: BagReport, options: WriteOptions) -> list[Path]:
        (out / "partial.txt").write_text("half", encoding="utf-8")
        raise RuntimeError("disk on fire")

    monkeypatch.setitem(registry._WRITERS, "boom", half_then_fail)
    with pytest.raises(ReportError, match=r"town01.*boom.*disk on fire"):
        write_reports(tmp_path, _report(1), ["csv", "boom", "markdown"])
    after = {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["town01"]


def test_failing_first_write_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fail(out: Path, report: BagReport, options: WriteOptions) -> list[Path]:
        raise ReportError(f"{out}: cannot write")

    monkeypatch.setitem(registry._WRITERS, "boom", fail)
    with pytest.raises(ReportError):
        write_reports(tmp_path, _report(), ["csv", "boom"])
    assert list(tmp_path.iterdir()) == []


def test_bad_chain_step_or_evidence_is_a_report_error(tmp_path: Path) -> None:
    bad_chain = BagReport("b", "b.bag", [_finding(0, bag="b", chain=("a > b",))])
    with pytest.raises(ReportError, match="chain step"):
        write_reports(tmp_path, bad_chain, ["csv"])
    bad_evidence = BagReport("b", "b.bag", [_finding(0, bag="b", evidence={"x": object()})])
    with pytest.raises(ReportError, match=r"evidence\.x"):
        write_reports(tmp_path, bad_evidence, ["csv"])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bag", ["", ".hidden", "a/b", "..", "a\\b"])
def test_bag_names_that_are_not_folder_names_are_refused(tmp_path: Path, bag: str) -> None:
    with pytest.raises(ReportError, match="bag name"):
        write_reports(tmp_path, BagReport(bag, "x.bag"), ["csv"])


def test_evidence_numpy_values_and_nan_become_plain_json(tmp_path: Path) -> None:
    ev = {"n": np.int64(3), "d": np.float32(1.5), "arr": np.array([1, 2]), "gone": float("nan")}
    write_reports(tmp_path, BagReport("b", "b.bag", [_finding(0, bag="b", evidence=ev)]), ["csv"])
    assert load(tmp_path / "b")["evidence"][0] == {"n": 3, "d": 1.5, "arr": [1, 2], "gone": None}


def test_report_folder_is_as_readable_as_a_folder_the_user_makes(tmp_path: Path) -> None:
    write_reports(tmp_path, _report(with_scenes=False))
    plain = tmp_path / "plain"
    plain.mkdir()
    assert (tmp_path / "town01").stat().st_mode == plain.stat().st_mode  # not mkdtemp's 0700


def test_timeline_mcap_holds_findings_as_foxglove_logs_and_every_verdict(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    from reports.timeline import timeline_bytes

    report = _report(with_scenes=False)
    write_reports(tmp_path, report, ["timeline"])
    data = (tmp_path / "town01" / "timeline.mcap").read_bytes()
    assert data == timeline_bytes(report)  # deterministic
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None
    by_topic = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert by_topic == {
        "/audit/findings": "foxglove.Log",
        "/audit/verdicts": "commonsense_audit.FrameVerdict",
    }
    logs, verdicts = [], []
    for _schema, channel, message in reader.iter_messages(log_time_order=True):
        body = json.loads(message.data)
        stamp = body["timestamp"]["sec"] * 10**9 + body["timestamp"]["nsec"]
        assert message.log_time == message.publish_time == stamp
        (logs if channel.topic == "/audit/findings" else verdicts).append(body)
    assert [m["level"] for m in logs] == [3, 3, 3]  # warning
    assert logs[1]["name"] == "traffic_light.red_by_stopped_lead on /labels/traffic_light"
    assert logs[1]["message"].startswith(report.findings[1].explanation)
    assert "frames 10-14" in logs[1]["message"] and logs[1]["file"] == "town01"
    assert [v["frame"] for v in verdicts] == [0, 1, 2, 3, 4]
    assert all(v["corrected_differs"] for v in verdicts)  # green claimed, red corrected
