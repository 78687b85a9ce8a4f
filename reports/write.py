"""write_reports(): every writer into a temporary sibling folder, then one rename into place."""

from __future__ import annotations

import os
import shutil
import uuid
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


def _check_bag_name(bag: str) -> None:
    # the bag name becomes one folder name: no separators, no dot-names (those are temporaries)
    if not bag or bag.startswith(".") or "/" in bag or "\\" in bag or "\x00" in bag:
        raise ReportError(f"bag name {bag!r} cannot be a report folder name")


def _swap_into_place(tmp: Path, final: Path) -> None:
    """Replace `final` by `tmp`; on failure the previous `final` is back where it was."""
    if final.exists() and not final.is_dir():
        raise ReportError(f"{final}: exists and is not a folder")
    if not final.exists():
        os.rename(tmp, final)
        return
    old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
    os.rename(final, old)
    try:
        os.rename(tmp, final)
    except OSError:
        os.rename(old, final)
        raise
    shutil.rmtree(old, ignore_errors=True)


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
    final = out / report.bag
    try:
        out.mkdir(parents=True, exist_ok=True)
        # not tempfile.mkdtemp: its 0700 would survive the rename, and a nightly report folder
        # must be as readable as any folder the user makes (mkdir honours the umask)
        tmp = out / f".{report.bag}.tmp-{uuid.uuid4().hex}"
        tmp.mkdir()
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
            _swap_into_place(tmp, final)
        except OSError as err:
            raise ReportError(
                f"{final}: cannot move the finished report into place ({err})"
            ) from err
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [final / p for p in written]
