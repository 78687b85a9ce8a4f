"""The `audit` command line (placeholder until the pipeline lands)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    print("audit: not yet implemented", file=sys.stderr)
    return 2
