"""End to end through the perception path: the shipped light model on a sample bag's camera,
its claims audited as `offline/traffic_light`, both invocation modes, and the frame tables."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest

from audit.cli import main
from perception.weights import WEIGHTS_DIR

SAMPLES = Path(__file__).resolve().parents[1] / "sample_bags"
BAG = SAMPLES / "clean_grid.bag"


def _copy_weights(dest: Path) -> Path:
    """The shipped traffic-light model's files (weights, config, feature density) in `dest`."""
    dest.mkdir()
    for path in WEIGHTS_DIR.glob("tl_evidential.*"):
        shutil.copy(path, dest)
    return dest


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("eval")
    args = [str(BAG), "--perception", "--invoke", "uncertainty", "--out", str(out), "--quiet"]
    assert main(["eval", *args]) == 0
    return out


def test_offline_claims_are_audited_like_any_source(evaluated: Path) -> None:
    summary = json.loads((evaluated / "clean_grid.bag" / "summary.json").read_text())
    assert "offline/traffic_light" in summary["inputs"]["claim_sources"]
    assert summary["inputs"]["perception"] is True
    frames = pd.read_csv(evaluated / "clean_grid.bag" / "frames.csv")
    offline = frames[frames["source"] == "offline/traffic_light"]
    assert len(offline) > 0
    assert set(offline["claimed"]) <= {"red", "green", "none"}  # the model's binary claim
    assert len(offline) == summary["frames_total"]  # every frame, "none" where no light


def test_frame_tables_have_both_modes_and_all_three_systems(evaluated: Path) -> None:
    table = pd.read_csv(evaluated / "eval_frames.csv")
    assert sorted(zip(table["invoke"], table["system"], strict=True)) == sorted(
        (m, s) for m in ("always", "uncertainty") for s in ("baseline", "logic", "hybrid")
    )
    by = table.set_index(["invoke", "system"])
    n = int(by.loc[("always", "baseline"), "frames"])
    assert by.loc[("always", "baseline"), "share_reasoned"] == 1.0
    reasoned = int(by.loc[("uncertainty", "hybrid"), "frames_reasoned"])
    assert 0 < reasoned < n
    assert by.loc[("uncertainty", "hybrid"), "share_reasoned"] == pytest.approx(reasoned / n)
    # the baseline does not depend on the mode; the hybrid only ever corrects it here
    assert by.loc[("always", "baseline"), "f1"] == by.loc[("uncertainty", "baseline"), "f1"]
    assert by.loc[("always", "hybrid"), "f1"] >= by.loc[("always", "baseline"), "f1"]
    summary = json.loads((evaluated / "clean_grid.bag" / "summary.json").read_text())
    assert summary["frames_reasoned"] == reasoned
    text = (evaluated / "eval_frames.md").read_text()
    assert "mean_when_wrong" in text and "gain_kept" in text


def test_a_threshold_above_every_uncertainty_reasons_on_no_frame(tmp_path: Path) -> None:
    args = [str(BAG), "--perception", "--invoke", "uncertainty", "--threshold", "0.5"]
    assert main(["eval", *args, "--out", str(tmp_path), "--quiet"]) == 0
    by = pd.read_csv(tmp_path / "eval_frames.csv").set_index(["invoke", "system"])
    assert by.loc[("uncertainty", "hybrid"), "frames_reasoned"] == 0  # aleatoric <= -0.5
    assert by.loc[("uncertainty", "hybrid"), "f1"] == by.loc[("uncertainty", "baseline"), "f1"]


def test_weights_dir_runs_weights_from_another_folder(evaluated: Path, tmp_path: Path) -> None:
    mine = _copy_weights(tmp_path / "weights")
    config = tmp_path / "audit.toml"
    config.write_text(f'[perception]\nweights_dir = "{mine}"\n')
    args = [str(BAG), "--perception", "--invoke", "uncertainty", "--config", str(config)]
    assert main(["eval", *args, "--out", str(tmp_path / "out"), "--quiet"]) == 0
    ours = pd.read_csv(tmp_path / "out" / "eval_frames.csv")
    pd.testing.assert_frame_equal(ours, pd.read_csv(evaluated / "eval_frames.csv"))


def test_weights_dir_without_the_model_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "audit.toml"
    config.write_text(f'[perception]\nweights_dir = "{tmp_path / "nowhere"}"\n')
    args = [str(BAG), "--perception", "--config", str(config), "--out", str(tmp_path / "o")]
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nowhere" in err and "Traceback" not in err
    # the run stops, but a nightly job still gets its summary with the reason
    run = json.loads((tmp_path / "o" / "run-summary.json").read_text())
    assert run["exit_code"] == 2 and "nowhere" in run["error"]
    assert [b["status"] for b in run["bags"]] == ["not audited"]
    assert run["failed"] == run["logs"] == 1


def test_calibrated_threshold_comes_from_the_model_config(tmp_path: Path) -> None:
    from perception import calibrated_threshold, load_light_model

    args = [str(BAG), "--perception", "--invoke", "uncertainty", "--threshold", "calibrated"]
    assert main(["eval", *args, "--out", str(tmp_path), "--quiet"]) == 0
    text = (tmp_path / "eval_frames.md").read_text()
    expected = calibrated_threshold(load_light_model("tl_evidential").config, "aleatoric", 0.95)
    assert f"| clean_grid.bag | aleatoric | {expected:.3f} |" in text
    summary = json.loads((tmp_path / "clean_grid.bag" / "summary.json").read_text())
    gate = summary["invocation"]
    assert gate["threshold"] == "calibrated" and gate["uncertainty"] == "aleatoric"
    assert gate["threshold_value"] == pytest.approx(expected)
    report = (tmp_path / "clean_grid.bag" / "report.md").read_text()
    assert f"(where aleatoric uncertainty > {expected:.3f}, calibrated threshold)" in report
    by = pd.read_csv(tmp_path / "eval_frames.csv").set_index(["invoke", "system"])
    assert (
        0
        < by.loc[("uncertainty", "hybrid"), "frames_reasoned"]
        < by.loc[("uncertainty", "hybrid"), "frames"]
    )


@pytest.mark.parametrize(
    ("missing", "invoke", "needle"),
    [
        ("calibration", 'threshold = "calibrated"', "no uncertainty calibration"),
        ("density", 'uncertainty = "distance"', "no feature density"),
    ],
)
def test_weights_without_what_the_gate_needs_are_one_line(
    missing: str, invoke: str, needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mine = _copy_weights(tmp_path / "weights")
    meta = json.loads((WEIGHTS_DIR / "tl_evidential.json").read_text())
    del meta["metrics"][missing]
    (mine / "tl_evidential.json").write_text(json.dumps(meta))
    config = tmp_path / "audit.toml"
    config.write_text(
        f'[perception]\nweights_dir = "{mine}"\n[invoke]\nmode = "uncertainty"\n{invoke}\n'
    )
    args = [str(BAG), "--perception", "--config", str(config), "--out", str(tmp_path / "o")]
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err


def test_distance_gate_reads_the_model_density(tmp_path: Path) -> None:
    from perception import calibrated_threshold, load_light_model

    config = tmp_path / "audit.toml"
    config.write_text(
        '[invoke]\nmode = "uncertainty"\nthreshold = "calibrated"\nuncertainty = "distance"\n'
    )
    args = [str(BAG), "--perception", "--config", str(config), "--out", str(tmp_path / "o")]
    assert main([*args, "--quiet"]) == 1  # the sample's one finding (see test above)
    summary = json.loads((tmp_path / "o" / "clean_grid.bag" / "summary.json").read_text())
    expected = calibrated_threshold(load_light_model("tl_evidential").config, "distance", 0.95)
    assert summary["invocation"]["uncertainty"] == "distance"
    assert summary["invocation"]["threshold_value"] == pytest.approx(expected)
    # clear weather: few of the 163 frames the model is asked about pass the bar (32 here)
    assert 0 < summary["frames_reasoned"] < 0.2 * summary["frames_total"]
    # clear weather, like the training data: no out-of-distribution warning
    assert not [w for w in summary["warnings"] if "outside its training data" in w]


def test_temporal_gate_reads_its_calibration_and_reasons_where_the_answer_moves(
    tmp_path: Path,
) -> None:
    from perception import calibrated_threshold, load_light_model

    gate = ["--invoke", "uncertainty", "--threshold", "calibrated", "--uncertainty", "temporal"]
    args = [str(BAG), "--perception", *gate, "--out", str(tmp_path / "o")]
    assert main([*args, "--quiet"]) in (0, 1)
    summary = json.loads((tmp_path / "o" / "clean_grid.bag" / "summary.json").read_text())
    expected = calibrated_threshold(load_light_model("tl_evidential").config, "temporal", 0.95)
    assert summary["invocation"]["uncertainty"] == "temporal"
    assert summary["invocation"]["threshold_value"] == pytest.approx(expected)
    # clear weather: the model's answer holds still on most governed frames
    assert 0 < summary["frames_reasoned"] < 0.2 * summary["frames_total"]


def test_not_red_gate_reasons_only_where_the_model_says_not_red(tmp_path: Path) -> None:
    gate = ["--invoke", "uncertainty", "--threshold", "calibrated", "--uncertainty", "temporal"]
    base = [str(BAG), "--perception", *gate, "--quiet"]
    assert main([*base, "--out", str(tmp_path / "all")]) in (0, 1)
    assert main([*base, "--invoke-claims", "not_red", "--out", str(tmp_path / "nr")]) in (0, 1)
    every, nr = (
        json.loads((tmp_path / d / "clean_grid.bag" / "summary.json").read_text())
        for d in ("all", "nr")
    )
    assert nr["invocation"]["claims"] == "not_red" and every["invocation"]["claims"] == "all"
    assert 0 < nr["frames_reasoned"] < every["frames_reasoned"]
    frames = pd.read_csv(tmp_path / "nr" / "clean_grid.bag" / "frames.csv")
    offline = frames[(frames["source"] == "offline/traffic_light") & (frames["reasoned"] == 1)]
    assert len(offline) and (offline["claimed"] != "red").all()  # no red claim was checked
    report = (tmp_path / "nr" / "clean_grid.bag" / "report.md").read_text()
    assert "threshold and the model claims not red)" in report


def test_a_log_unlike_the_training_data_is_flagged(tmp_path: Path) -> None:
    rain = SAMPLES / "town_spider_200_rain.mcap"
    assert main([str(rain), "--perception", "--out", str(tmp_path), "--quiet"]) == 1
    summary = json.loads((tmp_path / "town_spider_200_rain.mcap" / "summary.json").read_text())
    flagged = [w for w in summary["warnings"] if "outside its training data" in w]
    assert len(flagged) == 1 and "offline/traffic_light" in flagged[0]
    run = json.loads((tmp_path / "run-summary.json").read_text())
    assert run["bags"][0]["warnings"] == summary["warnings"]  # a nightly job sees it there too
    assert (
        "outside its training data"
        in (tmp_path / "town_spider_200_rain.mcap" / "report.md").read_text()
    )
    # the model flickers in rain: merged (the default 1 s), its firings make far fewer findings
    split = tmp_path / "split"
    args = [str(rain), "--perception", "--merge-gap", "0", "--out", str(split), "--quiet"]
    assert main(args) == 1

    def offline(folder: Path) -> pd.DataFrame:
        table = pd.read_csv(folder / "town_spider_200_rain.mcap" / "findings.csv")
        return table[table["source"] == "offline/traffic_light"]

    merged, apart = offline(tmp_path), offline(split)
    assert 0 < len(merged) < len(apart) / 2
    # docs/findings.md states these counts (it once said 11 into 2 where the run gave 12 into 4)
    doc = (SAMPLES.parent / "docs" / "findings.md").read_text()
    stated = re.search(
        r"the model's \(`offline/traffic_light`\) (\d+) findings with `--merge-gap 0` into (\d+)",
        doc,
    )
    assert stated, "docs/findings.md no longer states the merge-gap example"
    assert (int(stated.group(1)), int(stated.group(2))) == (len(apart), len(merged))
    assert merged["first_frame"].min() == apart["first_frame"].min()
    assert merged["last_frame"].max() == apart["last_frame"].max()


def test_both_modes_from_one_run_equal_two_separate_audits() -> None:
    import dataclasses

    from audit.config import AuditConfig, PerceptionConfig
    from audit.run.pipeline import audit_bag, audit_bag_modes

    cfg = AuditConfig(perception=PerceptionConfig(enabled=True))
    cfg = dataclasses.replace(cfg, report=dataclasses.replace(cfg.report, birdseye=False))
    shared = audit_bag_modes(BAG, cfg, ("always", "uncertainty"))
    for mode, together in zip(("always", "uncertainty"), shared, strict=True):
        alone = audit_bag(
            BAG, dataclasses.replace(cfg, invoke=dataclasses.replace(cfg.invoke, mode=mode))
        )
        assert together.findings == alone.findings
        assert together.report.verdicts == alone.report.verdicts
        assert together.frames_reasoned == alone.frames_reasoned
        assert together.report.summary["inputs"] == alone.report.summary["inputs"]
    assert shared[1].frames_reasoned < shared[0].frames_reasoned


def test_a_log_without_camera_loses_the_offline_stream_not_its_audit(tmp_path: Path) -> None:
    """A nightly --perception run over logs of which one has no camera: that log is audited on
    its other claim streams (every frame, with nothing to gate on) and says why; only the frame
    evaluation, which needs the model's claims, refuses it in one line."""
    import contextlib
    import io

    from bagfactory import BagSpec, LightSpec, ObjectSpec, write_bag

    objects = tuple(ObjectSpec(track_id=100 + k, x0_m=10.0 * k, y0_m=3.5) for k in range(4))
    spec = BagSpec(
        frames=40,
        objects=objects,
        lights=(LightSpec(light_id=1, x_m=50.0, y_m=0.0),),
        light_claims={
            "/labels/traffic_light": [(True, 1, 2)] * 40,
            "/ground_truth/traffic_light": [(True, 1, 2)] * 40,
        },
        status={0: {1: 2}},
    )
    bag = write_bag(tmp_path / "nocam", spec, "ros1")
    out = tmp_path / "out"
    args = [str(bag), "--perception", "--invoke", "uncertainty", "--out", str(out), "--quiet"]
    assert main(args) in (0, 1)
    summary = json.loads((out / bag.name / "summary.json").read_text())
    assert summary["frames_reasoned"] == summary["frames_total"] == 40
    assert "offline/traffic_light" not in summary["inputs"]["claim_sources"]
    notes = [w for w in summary["warnings"] if "no front-camera images" in w]
    assert len(notes) == 1 and "every frame" in notes[0]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        manifest = SAMPLES / "clean_grid.manifest.csv"  # no injected error: header only
        ev = ["eval", str(bag), "--perception", "--manifest", str(manifest)]
        rc = main([*ev, "--out", str(tmp_path / "ev"), "--quiet"])
    assert rc == 2 and "no front-camera images to run it on" in err.getvalue()
