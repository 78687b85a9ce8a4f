"""The progress display of `audit run` / `audit eval` on stderr (a `ProgressSink`)."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from audit.cli.terminal import for_terminal


class Progress:
    """Progress on stderr: a tqdm bar over the logs when stderr is a terminal, else one line
    per stage (what a nightly job's log file wants). `quiet` silences both."""

    def __init__(self, total: int, quiet: bool, out: Path = Path(".")) -> None:
        from tqdm import tqdm

        self.quiet = quiet
        self.out = out
        self.total = total
        self.index = 0
        self.name = ""
        self.t0 = time.perf_counter()
        self.bar = tqdm(
            total=total,
            unit="log",
            file=sys.stderr,
            disable=quiet or not sys.stderr.isatty(),
            dynamic_ncols=True,
        )

    def start(self, path: Path) -> None:
        if self.index:
            self.bar.update(1)
        self.index += 1
        self.name = path.name
        self.t0 = time.perf_counter()

    def __call__(self, stage: str) -> None:
        if self.quiet:
            return
        if not self.bar.disable:
            self.bar.set_postfix_str(for_terminal(f"{self.name}: {stage}"))
            return
        print(
            for_terminal(
                f"[{self.index}/{self.total}] {self.name}: {stage} "
                f"({time.perf_counter() - self.t0:.1f} s)"
            ),
            file=sys.stderr,
            flush=True,
        )

    def finish(self, outcome: Any) -> None:
        """One line per log as it ends: its error, or (unless quiet) where its report is."""
        result = outcome.result
        skipped = getattr(outcome, "skipped", None)
        if skipped is not None:  # unchanged since it was audited (an incremental run)
            if self.quiet:
                return
            bag = skipped["entry"].get("bag", "")
            line = (
                f"{outcome.path}: unchanged since run {skipped.get('run_id', '?')}, skipped "
                f"-> {self.out / str(bag)}/report.md"
            )
        elif result is None:
            line = f"audit: error: {outcome.error}"
        elif self.quiet:
            return
        else:
            inputs = result.report.summary.get("inputs", {})
            audited = inputs.get("claim_sources")
            nothing = "" if audited else " (no claim stream: nothing to audit)"
            warned = len(result.report.summary.get("warnings", []))
            said = f", {warned} warning(s) in the report" if warned else ""
            line = (
                f"{outcome.path}: {len(result.findings)} finding(s) in {result.n_frames} "
                f"frames{nothing}{said} -> {self.out / result.report.bag}/report.md"
            )
        self.bar.write(for_terminal(line), file=sys.stderr)

    def close(self) -> None:
        if self.index:
            self.bar.update(1)
        self.bar.close()
