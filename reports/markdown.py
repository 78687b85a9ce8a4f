"""report.md: summary per rule and source, evidence coverage, then every incident explained."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from datalog.findings import Finding
from reports.birdseye import scene_caption, write_scene_png
from reports.clips import write_clip
from reports.escape import md_code, md_text
from reports.model import BagReport, Scene, summary_counts
from reports.registry import WriteOptions, register_writer
from reports.tables import CHAIN_SEP, FINDINGS_CSV, write_text

REPORT_MD = "report.md"
IMG_DIR = "img"


def picture_name(index: int) -> str:
    return f"{IMG_DIR}/finding_{index}.png"


def clip_name(index: int) -> str:
    return f"{IMG_DIR}/finding_{index}.gif"


def _seconds(ns: int) -> str:
    return f"{ns / 1e9:.3f} s"


def _summary_section(report: BagReport) -> list[str]:
    counts = summary_counts(report.findings)
    lines = ["## Summary", ""]
    s = report.summary
    too_few = s.get("too_few_reasoned")
    if isinstance(too_few, str) and too_few:
        lines += [f"**Warning:** {too_few}.", ""]
    lines.append(f"- input: {md_code(report.path)}")
    lines.append(f"- findings: {counts['findings']}")
    if "frames_reasoned" in s or "frames_total" in s:
        total = s.get("frames_total", "not recorded")
        line = f"- frames reasoned: {s.get('frames_reasoned', 'not recorded')} of {total}"
        gate = s.get("invocation")
        if isinstance(gate, Mapping) and isinstance(gate.get("threshold_value"), int | float):
            claims = " and the model claims not red" if gate.get("claims") == "not_red" else ""
            line += (
                f" (where {md_text(gate.get('uncertainty', 'model'))} uncertainty > "
                f"{gate['threshold_value']:.3f}, {md_text(gate.get('threshold', ''))} "
                f"threshold{claims})"
            )
        claimed, reasoned = s.get("frames_claimed"), s.get("frames_claimed_reasoned")
        if isinstance(too_few, str) and too_few and isinstance(claimed, int):
            line += f"; of the {claimed} claimed frames: {reasoned}"
        lines.append(line)
    if "run_time_s" in s:
        lines.append(f"- run time: {md_text(s['run_time_s'])} s")
    versions = s.get("versions")
    if isinstance(versions, Mapping) and versions:
        lines.append(
            "- versions: " + ", ".join(f"{md_text(k)} {md_text(v)}" for k, v in versions.items())
        )
    lines.append("")
    rows = counts["by_rule_source"]
    assert isinstance(rows, list)
    if not rows:
        inputs = s.get("inputs")
        sources = inputs.get("claim_sources") if isinstance(inputs, Mapping) else None
        if isinstance(sources, Sequence) and not isinstance(sources, str) and not sources:
            lines += ["This log has no claim stream, so there was nothing to audit.", ""]
        elif isinstance(too_few, str) and too_few:
            lines += ["No rule fired on the frames reasoned on; the rest were not audited.", ""]
        else:
            lines += ["No rule fired on any claim stream.", ""]
        return lines
    lines += ["| rule | source | incidents | frames |", "|---|---|---:|---:|"]
    for row in rows:
        lines.append(
            f"| {md_text(row['rule_id'])} | {md_text(row['source'])} | {row['findings']} "
            f"| {row['frames']} |"
        )
    lines.append("")
    return lines


# Role groups for the plain-words lines under the coverage table. A coverage entry may say
# its group in "kind"; else the log contract's role names tell (claims: label_*/perception_*).
_GROUPS = {
    "evidence": "Missing evidence, so the rules that need it could not use it",
    "claim": "Claim streams not in this log (nothing to audit there)",
    "ground_truth": "Ground truth not in this log (evaluation only; the rules never read it)",
}


def _role_group(role: str, info: Mapping[str, object]) -> str:
    kind = info.get("kind")
    if isinstance(kind, str) and kind in _GROUPS:
        return kind
    if role.startswith("ground_truth_") or role == "traffic_light_status":
        return "ground_truth"
    if role.startswith(("label_", "perception_")):
        return "claim"
    return "evidence"


def _coverage_section(summary: Mapping[str, object]) -> list[str]:
    lines = ["## Evidence coverage", ""]
    coverage = summary.get("coverage")
    if not isinstance(coverage, Mapping) or not coverage:
        return [*lines, "Coverage was not recorded for this run.", ""]
    lines += [
        "| role | topic | usable | messages | matched frames | note |",
        "|---|---|---|---:|---:|---|",
    ]
    missing: dict[str, list[str]] = {group: [] for group in _GROUPS}
    for role, raw in coverage.items():
        info: Mapping[str, object] = raw if isinstance(raw, Mapping) else {}
        usable = bool(info.get("usable", info.get("present", False)))
        topic = info.get("topic", "")
        note = str(info.get("error", "")) or ("" if info.get("present", usable) else "not in log")
        served_by = str(info.get("served_by", ""))
        if served_by:
            note = f"{note}; served by {served_by}" if note else f"served by {served_by}"
        lines.append(
            f"| {md_text(role)} | {md_text(topic)} | {'yes' if usable else 'no'} "
            f"| {md_text(info.get('messages', ''))} | {md_text(info.get('matched_frames', ''))} "
            f"| {md_text(note)} |"
        )
        if not usable and not served_by:
            missing[_role_group(str(role), info)].append(
                md_text(f"{role} ({topic}{': ' + note if note else ''})")
            )
    lines.append("")
    for group, items in missing.items():
        if items:
            lines += [f"{_GROUPS[group]}: " + "; ".join(items) + ".", ""]
    if not missing["evidence"]:
        lines += ["Every evidence role was served.", ""]
    if summary.get("junctions_approximated") is True:
        lines += [
            "Junctions were approximated around traffic-light trigger volumes "
            "(the log has no junction topic).",
            "",
        ]
    warnings = summary.get("warnings")
    if isinstance(warnings, Sequence) and not isinstance(warnings, str) and warnings:
        lines += ["Warnings:", ""] + [f"- {md_text(w)}" for w in warnings] + [""]
    return lines


def _time(f: Finding) -> str:
    """ "15.4 s – 17.4 s into the log (log clock ..., stamp_ns ...)"; the log clock alone for a
    finding that does not know its time into the log (read from an older findings.csv)."""
    clock = f"{_seconds(f.start_ns)} – {_seconds(f.end_ns)}"
    stamps = f"stamp_ns {f.start_ns}–{f.end_ns}"
    if f.start_s is None or f.end_s is None:
        return f"{clock} ({stamps})"
    return f"{f.start_s:.1f} s – {f.end_s:.1f} s into the log (log clock {clock}, {stamps})"


def _where(f: Finding) -> list[str]:
    """The light and the estimated obstacle position, where the finding names them."""
    lines = [f"- light: {md_text(f.light_id)}"] if f.light_id else []
    if f.obstacle_x_m is not None and f.obstacle_y_m is not None:
        lines.append(
            f"- estimated obstacle position (map frame): x {f.obstacle_x_m:.1f} m, "
            f"y {f.obstacle_y_m:.1f} m"
        )
    return lines


def _explanation(text: str) -> list[str]:
    return [f"> {md_text(line)}" if line else ">" for line in text.split("\n")]


def _picture_lines(n: int, picture: str, scene: Scene | None, clip: str | None) -> list[str]:
    lines = [f"![bird's-eye view of finding {n}]({picture})", ""]
    if scene is not None:
        when = f"frame {scene.frame}"
        if scene.time_s is not None:
            when += f", {scene.time_s:.1f} s into the log"
        why = f": {md_text(scene.why)}" if scene.why else ""
        lines += [f"The picture shows {when}{why}.", ""]
    if clip is not None:
        lines += [f"Clip of the seconds around it: [{clip}]({clip})", ""]
    return lines


def _incident(
    n: int,
    f: Finding,
    picture: str | None,
    missing_note: str,
    scene: Scene | None = None,
    clip: str | None = None,
) -> list[str]:
    chain = CHAIN_SEP.join(f.chain) if f.chain else "(none recorded)"
    lines = [
        f"### {n}. {md_code(f.rule_id)} on {md_code(f.source)}",
        "",
        f"- frames: {f.first_frame}–{f.last_frame} ({f.frames} {_plural(f.frames, 'frame')})",
        f"- time: {_time(f)}",
        f"- claimed: {md_code(f.claimed)}, inferred: {md_code(f.inferred)}",
        *_where(f),
        f"- confidence (a support score, not a probability): {f.confidence:.2f}, "
        f"severity: {f.severity}",
        f"- chain: {md_code(chain)}",
        "",
        *_explanation(f.explanation),
        "",
    ]
    if picture is not None:
        lines += _picture_lines(n, picture, scene, clip)
    elif missing_note:
        lines += [f"_{missing_note}_", ""]
    return lines


def _missing_picture_note(index: int, options: WriteOptions) -> str:
    if not options.birdseye:
        return ""
    if index >= options.max_pictures:
        return "No picture: the picture cap was reached."
    return "No picture: no scene was recorded for this incident."


@register_writer("markdown")
def write_markdown(folder: Path, report: BagReport, options: WriteOptions) -> list[Path]:
    """report.md, its pictures img/finding_<n>.png and clips img/finding_<n>.gif (n: the
    finding's 0-based index)."""
    written: list[Path] = []
    pictures: dict[int, str] = {}
    clips: dict[int, str] = {}
    with_scene = [i for i in range(len(report.findings)) if i in report.scenes]
    if options.birdseye:
        for i in with_scene[: max(options.max_pictures, 0)]:
            name = picture_name(i)
            scene = report.scenes[i]
            caption = scene_caption(i, report.findings[i], scene)
            write_scene_png(folder / name, scene, caption=caption)
            pictures[i] = name
            written.append(Path(name))
            if options.clips and report.clips.get(i):
                write_clip(folder / clip_name(i), i, report.findings[i], report.clips[i])
                clips[i] = clip_name(i)
                written.append(Path(clip_name(i)))
    lines = [f"# Audit report: {md_text(report.bag)}", ""]
    lines += _summary_section(report)
    lines += _coverage_section(report.summary)
    lines += ["## Incidents", ""]
    if not report.findings:
        lines += ["None.", ""]
    elif not options.birdseye:
        lines += ["Bird's-eye pictures are switched off for this run.", ""]
    elif len(report.findings) > options.max_pictures:
        # the pipeline may hand scenes for the first max_pictures findings only: count findings
        lines += [
            f"Pictures are capped at {options.max_pictures}: {len(pictures)} of "
            f"{len(report.findings)} incidents are drawn.",
            "",
        ]
    lines.append(f"Machine-readable: [{FINDINGS_CSV}]({FINDINGS_CSV}).")
    lines.append("")
    for i, f in enumerate(report.findings):
        lines += _incident(
            i,
            f,
            pictures.get(i),
            _missing_picture_note(i, options),
            report.scenes.get(i),
            clips.get(i),
        )
    write_text(folder / REPORT_MD, "\n".join(lines))
    return [Path(REPORT_MD), *written]


def _plural(n: int, word: str) -> str:
    return word if n == 1 else f"{word}s"
