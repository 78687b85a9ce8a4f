"""The bird's-eye model on held-out logs: IoU per class, the paper's Tables 2 and 4 analogues.

    python bench/eval_bev.py [--out bench/.cache/bev] [--weights DIR] [--only NAME ...]

Simulates (once, cached) the held-out logs below with `--surround`, then per log:
- IoU per class of the model's grid against /ground_truth/bev (every frame with the rig);
- per frame, "an obstacle directly ahead" (the scenario's obstacle, id 999, 0..50 m ahead and
  within 6 m either side, /ground_truth/objects) for the baseline (an `offline/objects` box
  within 3 m of it), the logic (an obstacle-pack finding on `offline/objects` covering the
  frame) and the hybrid (either), reasoning on every frame (Table 2) and only where the
  epistemic uncertainty ahead passes the model's static threshold (Table 4), with the share
  of frames reasoned; and the mean epistemic uncertainty ahead on frames with and without an
  animal directly ahead.

The held-out seeds were declared here, in the commit that added this script, before any of
these logs was simulated or any result looked at. They differ from the training logs (7001 to
7004), the sample bags (11 to 16) and the other held-out sets (501 to 510, 4001 to 9104).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_COMMON = ["--surround", "--no-camera", "--duration", "40", "--flip-rate", "0"]
# name -> `audit simulate` arguments (held out: declared before any result)
CLEAR: dict[str, list[str]] = {
    "bev_clear_obstacle": [
        "--scenario",
        "obstacle",
        "--obstacle",
        "vehicle",
        "--vehicles",
        "120",
        "--seed",
        "7101",
    ],
    "bev_clear_spider": [
        "--scenario",
        "mixed",
        "--network",
        "spider",
        "--vehicles",
        "150",
        "--seed",
        "7102",
    ],
}
STOPPED: dict[str, list[str]] = {
    "bev_stopped_obstacle": [
        "--scenario",
        "obstacle",
        "--obstacle",
        "vehicle",
        "--vehicles",
        "150",
        "--seed",
        "7301",
    ],
    "bev_stopped_grid": [
        "--scenario",
        "mixed",
        "--network",
        "grid",
        "--obstacle",
        "vehicle",
        "--vehicles",
        "150",
        "--seed",
        "7302",
    ],
}
ANIMAL: dict[str, list[str]] = {
    "bev_animal_obstacle": [
        "--scenario",
        "obstacle",
        "--obstacle",
        "animal",
        "--vehicles",
        "150",
        "--seed",
        "7201",
    ],
    "bev_animal_grid": [
        "--scenario",
        "mixed",
        "--network",
        "grid",
        "--obstacle",
        "animal",
        "--vehicles",
        "150",
        "--seed",
        "7202",
    ],
}
OBSTACLE_ID = 999
AHEAD_M = (0.0, 50.0)
AHEAD_HALF_WIDTH_M = 6.0
MATCH_M = 3.0
# the paper's rows (Tables 2 and 4): accuracy, precision, recall, F1 of its baseline and hybrid
PAPER_TABLE2 = {"Town 3.0 Dense": ((0.4943, 1, 0.4943, 0.6615), (1, 1, 1, 1))}
PAPER_TABLE4 = {
    "Town 3": ((0.9300, None, 0, None), (0.9495, 1, 0.2857, 0.4440)),
    "Town 4": ((0.9400, None, 0, None), (0.9597, 1, 0.3333, 0.5000)),
}


def simulate(out: Path, name: str, args: list[str]) -> Path:
    bag = out / f"{name}.bag"
    if not bag.exists():
        cmd = [sys.executable, "-m", "audit", "simulate", *args, *_COMMON, "--quiet"]
        subprocess.run([*cmd, "--out", str(bag)], check=True, stdout=subprocess.DEVNULL)
    return bag


def _scores(truth: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    tp = int(np.sum(truth & pred))
    fp = int(np.sum(~truth & pred))
    fn = int(np.sum(truth & ~pred))
    tn = int(np.sum(~truth & ~pred))
    precision = tp / (tp + fp) if tp + fp else math.nan
    recall = tp / (tp + fn) if tp + fn else math.nan
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else math.nan
    return {
        "accuracy": (tp + tn) / max(1, len(truth)),
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
    }


def _ahead(ego: Any, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(ego.yaw_rad), np.sin(ego.yaw_rad)
    dx, dy = x - ego.x_m, y - ego.y_m
    return c * dx + s * dy, -s * dx + c * dy


def evaluate(bag: Path, weights: Path | None) -> dict[str, Any]:
    import dataclasses

    from audit.bev import OFFLINE_OBJECTS_SOURCE, run_bev
    from audit.config import AuditConfig
    from audit.ingest import read_log
    from audit.ingest.surround import decode_grid, read_bev_truth, read_surround
    from audit.ingest.tables import DEFAULT_TOPICS
    from audit.run.pipeline import audit_bag_modes
    from perception import load_model
    from perception.bev import camera_names

    model = load_model("bev_lss", weights)
    tables = read_log(bag, DEFAULT_TOPICS)
    run = run_bev(tables, bag, model)  # type: ignore[arg-type]
    assert not isinstance(run, str), run
    # IoU per class against the truth, recomputed frame by frame (the grids are large)
    truth_ns, payloads = read_bev_truth(bag)
    frames = read_surround(bag, camera_names(model.config), truth_ns)
    inter = np.zeros(4)
    union = np.zeros(4)
    for fr, images in frames.iter_batches(16):  # type: ignore[union-attr]
        pred = model.predict(images).label  # type: ignore[attr-defined]
        truth = np.stack([decode_grid(payloads[int(f)]) for f in fr])
        for k in range(4):
            inter[k] += np.sum((truth == k) & (pred == k))
            union[k] += np.sum((truth == k) | (pred == k))
    names = model.config.label_names
    iou = {n: float(inter[k] / union[k]) if union[k] else math.nan for k, n in enumerate(names)}

    n = tables.n_frames
    ego = tables.ego
    gt = tables.truth_objects
    ob = gt[gt["track_id"] == OBSTACLE_ID] if gt is not None else gt
    truth = np.zeros(n, dtype=bool)
    ob_xy = np.full((n, 2), np.nan)
    if ob is not None and len(ob):
        e = ego.set_index("frame").loc[ob["frame"]]
        fwd, left = _ahead(e, ob["x_m"].to_numpy(), ob["y_m"].to_numpy())
        ok = (fwd >= AHEAD_M[0]) & (fwd <= AHEAD_M[1]) & (np.abs(left) <= AHEAD_HALF_WIDTH_M)
        truth[ob["frame"].to_numpy()[ok]] = True
        ob_xy[ob["frame"].to_numpy()] = ob[["x_m", "y_m"]].to_numpy()
    baseline = np.zeros(n, dtype=bool)
    for f, g in run.objects.groupby("frame"):
        d = np.hypot(g["x_m"] - ob_xy[f, 0], g["y_m"] - ob_xy[f, 1])
        baseline[int(f)] = bool((d <= MATCH_M).any())
    cfg = AuditConfig()
    cfg = dataclasses.replace(
        cfg,
        perception=dataclasses.replace(
            cfg.perception, enabled=True, weights_dir=str(weights or "")
        ),
    )
    results = audit_bag_modes(bag, cfg, ("always", "uncertainty"))
    rows: dict[str, Any] = {"bag": bag.stem, "frames": n, "iou": iou}
    for mode, res in zip(("always", "uncertainty"), results, strict=True):
        logic = np.zeros(n, dtype=bool)
        for fnd in res.findings:
            if fnd.source == OFFLINE_OBJECTS_SOURCE and fnd.rule_id.startswith("obstacle."):
                logic[fnd.first_frame : fnd.last_frame + 1] = True
        hybrid = baseline | logic
        rows[mode] = {
            "baseline": _scores(truth, baseline),
            "logic": _scores(truth, logic),
            "hybrid": _scores(truth, hybrid),
            "share_reasoned": res.frames_reasoned / max(1, n),
        }
    unc = run.uncertainty_ahead
    rows["uncertainty_ahead"] = {
        "with_obstacle": float(np.nanmean(unc[truth])) if truth.any() else math.nan,
        "without_obstacle": float(np.nanmean(unc[~truth])) if (~truth).any() else math.nan,
        "threshold": run.threshold,
    }
    return rows


def _fmt(v: float | None) -> str:
    return "N/A" if v is None or v != v else f"{v:.4f}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "bench" / ".cache" / "bev")
    p.add_argument("--weights", type=Path, default=None)
    p.add_argument("--only", nargs="*", default=None)
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    everything = {**CLEAR, **STOPPED, **ANIMAL}
    chosen = {k: v for k, v in everything.items() if not args.only or k in args.only}
    report = {}
    for name, sim_args in chosen.items():
        bag = simulate(args.out, name, sim_args)
        report[name] = evaluate(bag, args.weights)
        r = report[name]
        print(name, "IoU", {k: round(v, 3) for k, v in r["iou"].items()})
        for mode in ("always", "uncertainty"):
            for system in ("baseline", "logic", "hybrid"):
                s = r[mode][system]
                print(
                    f"  {mode:11s} {system:8s} acc {_fmt(s['accuracy'])} prec "
                    f"{_fmt(s['precision'])} rec {_fmt(s['recall'])} f1 {_fmt(s['f1'])}"
                )
            print(f"  {mode:11s} share reasoned {r[mode]['share_reasoned']:.3f}")
        u = r["uncertainty_ahead"]
        print(
            f"  epistemic ahead: with obstacle {_fmt(u['with_obstacle'])}, "
            f"without {_fmt(u['without_obstacle'])}, threshold {_fmt(u['threshold'])}"
        )
    (args.out / "eval_bev.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
