"""Reading findings back.

`audit.findings.load(out)` reads the findings store of an output folder (`<out>/store/`,
`audit.store`): the latest run by default, `run="all"` every run, or one run by its id;
each row names its `run_id`. A folder without a store (a bag folder, or the output of an
older version) is read as before: its findings.csv, or those of every bag folder under it
(`reports.load`).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from audit.errors import ConfigError
from audit.store import load_findings, store_dir
from reports import load as load_folders
from reports import to_findings

__all__ = ["load", "to_findings"]


def load(out: str | Path, run: str | None = None) -> pd.DataFrame:
    """The findings under `out`: of `run` ("latest", the default where there is a store;
    "all"; a run id; "latest~1" the run before the latest) from its store, else (no store,
    and `run` not given) its findings.csv files, with the dtypes of docs/findings.md."""
    out = Path(out)
    if store_dir(out).is_dir():
        return load_findings(out, run or "latest")
    if run is not None:
        raise ConfigError(f"{out}: no findings store here ({store_dir(out)}); run= needs one")
    return load_folders(out)
