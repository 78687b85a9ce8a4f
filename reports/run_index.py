"""index.md of a run: every log of `audit LOG ...` on one page, for a person opening the
nightly folder (the machines read run-summary.json, from which this page is made)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from reports.escape import md_link_target, md_text


def render_run_index(summary: Mapping[str, Any], out: Path) -> str:
    """The page for run-summary.json `summary`; links are relative to `out`, where it lies."""
    bags: Sequence[Mapping[str, Any]] = summary.get("bags", [])
    failed = [b for b in bags if b.get("status") != "ok"]
    lines = ["# Audit run", ""]
    n = summary.get("logs", len(bags))
    lines.append(
        f"{n} log{'' if n == 1 else 's'}: {len(bags) - len(failed)} audited, "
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
        if b.get("status") == "ok" and b.get("output"):
            target = Path(str(b["output"])) / "report.md"
            report = f"[report.md]({_link(target, out)})"
        status = str(b.get("status", ""))
        if status != "ok" and b.get("error"):
            status = f"{status}: {b['error']}"
        warnings = b.get("warnings")
        lines.append(
            f"| {md_text(b.get('input', ''))} | {md_text(status)} | {b.get('findings', '')} "
            f"| {b.get('findings_at_or_above_threshold', '')} | {b.get('frames', '')} "
            f"| {_reasoned(b)} | {len(warnings) if isinstance(warnings, list) else ''} "
            f"| {report} |"
        )
    nothing = [b for b in bags if b.get("status") == "ok" and b.get("claim_sources") == []]
    if nothing:
        lines += [
            "",
            f"{len(nothing)} of the audited logs had no claim stream, so their zero findings "
            "mean nothing was audited: " + ", ".join(md_text(b["input"]) for b in nothing) + ".",
        ]
    few = [b for b in bags if b.get("status") == "ok" and b.get("too_few_reasoned")]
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
    return "\n".join(lines) + "\n"


def _reasoned(b: Mapping[str, Any]) -> str:
    """Frames reasoned on, of all frames; and of the claimed frames where that is known."""
    if b.get("status") != "ok" or b.get("frames_reasoned") is None:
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
