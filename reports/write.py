"""write_reports(): every writer into a temporary sibling folder, then one swap into place
(reports/swap.py: the log folder's lock, its stale temporaries, the swap)."""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Sequence
from pathlib import Path

# imported for their @register_writer side effect
import reports.markdown
import reports.summary
import reports.tables
import reports.timeline  # noqa: F401
from reports.errors import ReportError
from reports.model import BagReport
from reports.registry import WriteOptions, get_writer, list_writers
from reports.swap import clean_stale, log_lock, new_temp, swap_into_place


def _check_bag_name(bag: str) -> None:
    # the bag name becomes one folder name: no separators, no dot-names (those are temporaries)
    if not bag or bag.startswith(".") or "/" in bag or "\\" in bag or "\x00" in bag:
        raise ReportError(f"bag name {bag!r} cannot be a report folder name")


def write_reports(
    out_dir: str | Path,
    report: BagReport,
    writers: Sequence[str] | None = None,
    *,
    options: WriteOptions | None = None,
) -> list[Path]:
    """Write `out_dir/<bag>/` with the named writers (default: all) and return the files.

    Atomic per bag: a failure leaves the previous folder (or none) and no temporary behind.
    """
    names = list_writers() if writers is None else list(dict.fromkeys(writers))
    fns = [get_writer(n) for n in names]  # unknown names fail before the disk is touched
    _check_bag_name(report.bag)
    opts = options or WriteOptions()
    out = Path(out_dir)
    bag = report.bag
    final = out / bag
    with contextlib.ExitStack() as stack:
        try:
            out.mkdir(parents=True, exist_ok=True)
            with log_lock(out, bag):
                clean_stale(out, bag)  # what a killed writer of this log left
                tmp = stack.enter_context(new_temp(out, bag))
        except OSError as err:
            raise ReportError(f"{out}: cannot create the report folder ({err})") from err
        try:
            written: list[Path] = []
            for name, fn in zip(names, fns):
                try:
                    written += fn(tmp, report, opts)
                except ReportError:
                    raise
                except Exception as err:  # a writer's bug still names the folder at fault
                    raise ReportError(f"{final}: writer {name!r} failed ({err})") from err
            try:
                with log_lock(out, bag):
                    swap_into_place(tmp, final)
            except OSError as err:
                raise ReportError(
                    f"{final}: cannot move the finished report into place ({err})"
                ) from err
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return [final / p for p in written]
