"""index.md of a run: every log of `audit LOG ...` on one page, for a person opening the
nightly folder (the machines read run-summary.json, from which this page is made)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from reports.escape import md_link_target, md_text


def render_run_index(
    summary: Mapping[str, Any], out: Path, runs: Sequence[Mapping[str, Any]] = ()
) -> str:
    """The page for run-summary.json `summary`; links are relative to `out`, where it lies.
    `runs`: the findings store's runs, newest first, listed at the end."""
    bags: Sequence[Mapping[str, Any]] = summary.get("bags", [])
    failed = [b for b in bags if b.get("status") not in ("ok", "skipped")]
    skipped = sum(b.get("status") == "skipped" for b in bags)
    lines = ["# Audit run", ""]
    if summary.get("run_id"):
        lines += [
            f"Run {md_text(summary['run_id'])}, {md_text(summary.get('start_time', ''))} to "
            f"{md_text(summary.get('end_time', ''))}.",
            "",
        ]
    n = summary.get("logs", len(bags))
    unchanged = f" ({skipped} of them unchanged since their last audit: skipped)" if skipped else ""
    lines.append(
        f"{n} log{'' if n == 1 else 's'}: {len(bags) - len(failed)} audited{unchanged}, "
        f"{summary.get('logs_with_findings', 0)} with findings at or above "
        f"{summary.get('min_severity', 'warning')}, {len(failed)} not audited. "
        f"Exit code {summary.get('exit_code', '')}."
    )
    if summary.get("error"):
        lines += ["", f"The run stopped: {md_text(summary['error'])}."]
    lines += [
        "",
        "| log | status | findings | at or above threshold | frames | frames reasoned "
        "| warnings | report |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for b in bags:
        report = ""
        if b.get("status") in ("ok", "skipped") and b.get("output"):
            target = Path(str(b["output"])) / "report.md"
            report = f"[report.md]({_link(target, out)})"
        status = str(b.get("status", ""))
        if status not in ("ok", "skipped") and b.get("error"):
            status = f"{status}: {b['error']}"
        elif status == "skipped":
            status = f"skipped: unchanged since run {b.get('audited_in_run', '?')}"
        warnings = b.get("warnings")
        lines.append(
            f"| {md_text(b.get('input', ''))} | {md_text(status)} | {b.get('findings', '')} "
            f"| {b.get('findings_at_or_above_threshold', '')} | {b.get('frames', '')} "
            f"| {_reasoned(b)} | {len(warnings) if isinstance(warnings, list) else ''} "
            f"| {report} |"
        )
    done = [b for b in bags if b.get("status") in ("ok", "skipped")]
    nothing = [b for b in done if b.get("claim_sources") == []]
    if nothing:
        lines += [
            "",
            f"{len(nothing)} of the audited logs had no claim stream, so their zero findings "
            "mean nothing was audited: " + ", ".join(md_text(b["input"]) for b in nothing) + ".",
        ]
    few = [b for b in done if b.get("too_few_reasoned")]
    if few:
        lines += [
            "",
            f"**Warning:** {len(few)} of the audited logs had too few of their claimed frames "
            "reasoned on (below [report] min_reasoned_share), so few or no findings there do "
            "not mean their claims are right: "
            + ", ".join(
                f"{md_text(b['input'])} ({b.get('frames_claimed_reasoned')} of "
                f"{b.get('frames_claimed')} claimed frames)"
                for b in few
            )
            + ".",
        ]
    if runs:
        lines += _runs_table(runs)
    return "\n".join(lines) + "\n"


def _runs_table(runs: Sequence[Mapping[str, Any]]) -> list[str]:
    """The findings store's runs, newest first: `audit diff` compares any two of them."""
    lines = [
        "",
        "## Runs in the findings store",
        "",
        "| run | started | ended | logs | audited | skipped | failed | findings "
        "| at or above threshold | success |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in runs:
        lines.append(
            f"| {md_text(r.get('run_id', ''))} | {md_text(r.get('start_time', ''))} "
            f"| {md_text(r.get('end_time', ''))} | {r.get('evaluated_logs', '')} "
            f"| {r.get('audited', '')} | {r.get('skipped', '')} | {r.get('failed', '')} "
            f"| {r.get('findings', '')} | {r.get('findings_at_or_above_threshold', '')} "
            f"| {'yes' if r.get('success') else 'no'} |"
        )
    return lines


def _reasoned(b: Mapping[str, Any]) -> str:
    """Frames reasoned on, of all frames; and of the claimed frames where that is known."""
    if b.get("status") not in ("ok", "skipped") or b.get("frames_reasoned") is None:
        return ""
    text = f"{b['frames_reasoned']} of {b.get('frames', '?')}"
    claimed, reasoned = b.get("frames_claimed"), b.get("frames_claimed_reasoned")
    if isinstance(claimed, int) and isinstance(reasoned, int):
        text += f" ({reasoned} of {claimed} claimed)"
    return text


def _link(target: Path, out: Path) -> str:
    try:
        rel = Path(os.path.relpath(target, out))
    except ValueError:  # another drive (Windows): the absolute path then
        rel = target
    return md_link_target(rel.as_posix())
