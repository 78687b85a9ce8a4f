"""A log's report folder, replaced safely when processes die or race.

`write_reports` fills a temporary sibling `.<log>.tmp-<hex>` and swaps it into place. Three
things make that survive kill -9 and a second writer of the same log:

- a lock per log folder (`log_lock`: flock on `.<log>.lock`, removed by its holder), held
  while temporaries are made, cleaned or swapped, so two writers never interleave a swap;
- each temporary locked by its writer for its whole life (`new_temp`), so the next writer of
  the log removes exactly the temporaries whose writer is dead (`clean_stale`), never the one
  a live process is still filling;
- the swap itself one atomic exchange where the file system has it (Linux renameat2
  RENAME_EXCHANGE): a reader never finds the folder missing; elsewhere two renames, with the
  previous folder restored on failure.

Without fcntl (Windows) there is no lock, and no temporary is ever taken for stale.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path

from reports.errors import ReportError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


def _lock_fd(fd: int, blocking: bool) -> bool:
    if fcntl is None:  # pragma: no cover - Windows
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    return True


@contextlib.contextmanager
def log_lock(out: Path, bag: str) -> Iterator[None]:
    """Hold the lock of `out/<bag>`. The lock file is unlinked by its holder before release;
    one who locked a file that is gone or replaced by then tries again."""
    path = out / f".{bag}.lock"
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            _lock_fd(fd, blocking=True)
            held = os.fstat(fd)
            try:
                now = os.stat(path)
            except FileNotFoundError:
                now = None
        except BaseException:
            os.close(fd)
            raise
        if now is not None and (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
            break
        os.close(fd)
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.close(fd)


def _stale_names(bag: str) -> re.Pattern[str]:
    return re.compile(rf"\.{re.escape(bag)}\.(tmp-[0-9a-f]{{32}}|old-[0-9a-f]{{8}})")


def clean_stale(out: Path, bag: str) -> None:
    """Under `log_lock`: remove the temporaries of `bag` whose writer is dead (a killed run's
    `.tmp-*`, an `.old-*` a swap left behind); a folder whose `bag` is missing gets its
    newest left-behind `.old-*` back first (a writer killed between the swap's renames)."""
    if fcntl is None:  # pragma: no cover - Windows: no way to tell a live writer
        return
    # best effort: a folder that cannot be cleaned is left for the next run
    with contextlib.suppress(OSError):
        _clean_stale(out, bag)


def _clean_stale(out: Path, bag: str) -> None:
    names = _stale_names(bag)
    stale = []
    for entry in out.iterdir():
        if not names.fullmatch(entry.name) or not entry.is_dir() or entry.is_symlink():
            continue
        try:
            fd = os.open(entry, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        except OSError:
            continue
        try:
            if _lock_fd(fd, blocking=False):  # its writer would hold it: that writer is gone
                stale.append(entry)
        finally:
            os.close(fd)
    final = out / bag
    olds = sorted((p for p in stale if ".old-" in p.name), key=lambda p: p.stat().st_mtime)
    if olds and not os.path.lexists(final):
        os.rename(olds[-1], final)
        stale.remove(olds[-1])
    for entry in stale:
        shutil.rmtree(entry, ignore_errors=True)


@contextlib.contextmanager
def new_temp(out: Path, bag: str) -> Iterator[Path]:
    """A fresh temporary folder for `bag`, locked by this process while the block runs (make
    it under `log_lock`: a cleaner then never sees it unlocked)."""
    # not tempfile.mkdtemp: its 0700 would survive the rename, and a nightly report folder
    # must be as readable as any folder the user makes (mkdir honours the umask)
    tmp = out / f".{bag}.tmp-{uuid.uuid4().hex}"
    tmp.mkdir()
    fd = os.open(tmp, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        _lock_fd(fd, blocking=True)
        yield tmp
    finally:
        os.close(fd)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2); False where it is not available."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    rc = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def swap_into_place(tmp: Path, final: Path) -> None:
    """Under `log_lock`: replace `final` by `tmp`; on failure the previous `final` is back
    where it was. What was `final` is removed."""
    if os.path.lexists(final) and (final.is_symlink() or not final.is_dir()):
        raise ReportError(f"{final}: exists and is not a folder")
    if not os.path.lexists(final):
        os.rename(tmp, final)
        return
    if _exchange(tmp, final):
        shutil.rmtree(tmp, ignore_errors=True)  # now the previous folder
        return
    old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
    os.rename(final, old)
    try:
        os.rename(tmp, final)
    except OSError:
        os.rename(old, final)
        raise
    shutil.rmtree(old, ignore_errors=True)
