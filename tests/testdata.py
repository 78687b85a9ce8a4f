"""Where the tests' committed data lives: inside the repository, so a fresh clone tests green.

`REALBAGS` holds third-party bags written by real ROS tooling, vendored unchanged with their
origins and licences in `tests/data/realbags/README.md`. Tests that modify a file copy it to
`tmp_path` first; none skips because a file is missing.
"""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
REALBAGS = DATA / "realbags"
