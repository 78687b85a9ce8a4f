"""Many logs: audit each and write its folder, one after another or in a process pool.

`audit_and_write(path, cfg, out, name) -> BagOutcome` is the unit: one log, audited and
written; `run_audit` maps it over the logs here (`jobs` > 1: a spawn pool), and a distributed
executor (Ray) would map the same function over a fleet's logs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import traceback
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from audit.atomic import write_text_atomic
from audit.config import AuditConfig
from audit.errors import IngestError, RunInterrupted, RunStopped, one_line_errors
from audit.ingest.budget import MemoryWatch, OverBudget
from audit.ingest.container import brief
from audit.run import fingerprint, pipeline
from audit.run.fingerprint import Incremental
from audit.run.pipeline import AuditResult, Progress, write_options
from reports import write_reports
from reports.errors import ReportError


@dataclass(frozen=True)
class BagOutcome:
    path: Path
    result: AuditResult | None
    error: str = ""  # one line naming the log: why it failed (result None)
    written: tuple[Path, ...] = ()
    error_type: str = ""  # the exception's type: IngestError, ReportError, or a bug's own
    traceback: Path | None = None  # an unexpected exception's traceback, for the bug report
    # an unchanged log passed over (result None): the record of its last good audit
    skipped: Mapping[str, Any] | None = None

    @classmethod
    def failed(cls, path: Path, err: BaseException, out: Path, name: str) -> BagOutcome:
        """`err` as this log's failure. The project's own errors are already one line; any
        other exception is a bug or a limit met (MemoryError): one line naming the log and
        the exception, and its traceback in `<out>/<name>/traceback.txt`, never on the
        terminal."""
        kind = type(err).__name__
        if isinstance(err, IngestError | ReportError):
            return cls(path, None, error=str(err), error_type=kind)
        saved = save_traceback(err, out / name)
        where = f"traceback in {saved}" if isinstance(saved, Path) else saved
        line = f"{path}: cannot audit the log: {brief(err)} (unexpected; {where})"
        return cls(
            path,
            None,
            error=line,
            error_type=kind,
            traceback=saved if isinstance(saved, Path) else None,
        )


TRACEBACK_FILE = "traceback.txt"


def save_traceback(err: BaseException, folder: Path) -> Path | str:
    """Write `err`'s traceback to `folder/traceback.txt` (atomically; beside a previous run's
    reports, which stay as they were); the path, or why it could not be written."""
    text = "".join(traceback.format_exception(err))
    path = folder / TRACEBACK_FILE
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, text)
    except OSError as os_err:
        return f"traceback not written: {path}: {os_err.strerror or os_err}"
    return path


def output_names(paths: Sequence[Path]) -> list[str]:
    """One output folder name per log named directly: its identity (`audit.run.identity`:
    its file name with the extension, `town.bag`), which depends on that log alone."""
    from audit.run.identity import identities

    return identities([(p, None) for p in paths])


class ProgressSink(Protocol):
    def start(self, path: Path) -> None: ...
    def __call__(self, stage: str) -> None: ...
    def finish(self, outcome: BagOutcome) -> None: ...  # each log as it ends, ok or failed


def run_audit(
    paths: Sequence[Path],
    cfg: AuditConfig,
    out: Path,
    progress: ProgressSink | None = None,
    *,
    jobs: int = 1,
    names: Sequence[str] | None = None,
    incremental: Incremental | None = None,
) -> list[BagOutcome]:
    """Audit every log and write its reports; the outcomes come back in the order of `paths`.

    Whatever goes wrong inside one log's audit costs that log (its outcome carries the
    one-line error; `BagOutcome.failed`) and the run goes on. A config, rule-pack or model
    error is the same for every log: it stops the run as `RunStopped`, which carries the
    outcomes of the logs finished before it.

    `jobs` > 1 audits that many logs at once, each in its own process (`audit_and_write`, the
    unit a distributed runner would map over the logs); stages are not reported then, only
    each log's `start` and `finish` as it ends, and each log's reasoning runs in its own
    process (`workers` = 1). `names`: each log's identity (default `output_names(paths)`).
    `incremental`: pass over the logs whose last result still stands (`audit_and_write`).
    """
    names = output_names(paths) if names is None else list(names)
    if jobs > 1 and len(paths) > 1:
        return _run_parallel(paths, names, cfg, out, progress, jobs, incremental)
    outcomes: list[BagOutcome] = []
    for path, name in zip(paths, names):
        try:  # a stop anywhere in here, the next log's start included, lists what is done
            if progress is not None:
                progress.start(path)
            outcomes.append(
                audit_and_write(path, cfg, out, name, progress, incremental=incremental)
            )
            if progress is not None:  # a stop while the log's line is printed: it is done
                progress.finish(outcomes[-1])
        except KeyboardInterrupt as err:
            raise RunInterrupted(list(outcomes)) from err
        except Exception as err:
            if not isinstance(err, one_line_errors()):
                raise
            raise RunStopped(str(err), list(outcomes)) from err
    return outcomes


def audit_and_write(
    path: Path,
    cfg: AuditConfig,
    out: Path,
    name: str,
    progress: Progress | None = None,
    *,
    torch_threads: int | None = None,
    incremental: Incremental | None = None,
) -> BagOutcome:
    """One log: audit it and write its report folder. Whatever goes wrong inside one log's
    audit (an unreadable log, an unwritable report, a bug, a MemoryError) is that log's
    outcome (`BagOutcome.failed`); a config, rule-pack or model error, the same for every
    log, is raised. `torch_threads` caps the model's CPU threads (a worker among several).

    With `incremental`, a log whose content and audit fingerprints match the record in its
    folder is passed over (`BagOutcome.skipped`), and a good audit leaves that record
    (`audit.run.fingerprint`), so every executor that maps this function gets both."""
    content: dict[str, Any] | None = None
    full: dict[str, Any] | None = None
    if incremental is not None:
        try:
            content = fingerprint.content_fingerprint(path)
            if incremental.verify:
                full = fingerprint.content_fingerprint(path, verify=True)
        except OSError:
            content = None  # unreadable: the audit below says why, in the log's own line
        record = None if incremental.force else fingerprint.read_record(out / name)
        if content is not None and fingerprint.still_stands(
            record, full or content, incremental.audit
        ):
            return BagOutcome(path, None, skipped=record)
    if torch_threads is not None and cfg.perception.enabled:
        from perception import set_threads

        set_threads(torch_threads)
    watch = MemoryWatch(path, cfg.ingest.max_memory_mb)
    try:
        with watch:  # [ingest] max_memory_mb: over it, this log fails alone
            # looked up on the module: a test replaces it there
            result = pipeline.audit_bag(path, cfg, progress, bag_name=name)
        written = write_reports(out, result.report, options=write_options(cfg))
    except OverBudget:
        return BagOutcome(path, None, error=watch.error(), error_type="MemoryBudgetError")
    except Exception as err:
        if isinstance(err, one_line_errors()) and not isinstance(err, IngestError | ReportError):
            raise
        return BagOutcome.failed(path, err, out, name)
    outcome = BagOutcome(path, result, written=tuple(written))
    if incremental is not None and content is not None:
        from audit.run.run_summary import bag_entry

        entry = bag_entry(outcome, cfg, out)
        # best effort: without its record the log is only audited again next time
        with contextlib.suppress(OSError):
            fingerprint.write_record(out / name, content, incremental, entry, full)
    return outcome


def _run_parallel(
    paths: Sequence[Path],
    names: Sequence[str],
    cfg: AuditConfig,
    out: Path,
    progress: ProgressSink | None,
    jobs: int,
    incremental: Incremental | None = None,
) -> list[BagOutcome]:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    from audit.run import interrupt

    one = dataclasses.replace(cfg, workers=1)  # the logs are the parallel unit now
    threads = max(1, (os.cpu_count() or 1) // jobs)  # the cores shared out, not oversubscribed
    done: dict[int, BagOutcome] = {}
    stop: BaseException | None = None
    # spawn, not fork: a fresh interpreter per worker shares no torch or pyDatalog state
    # each worker exits when this process dies (kill -9 included): install_worker(our pid)
    pool = ProcessPoolExecutor(
        jobs,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=interrupt.install_worker,
        initargs=(os.getpid(),),
    )
    pending: dict[Future[BagOutcome | None], int] = {}

    def collect(future: Future[BagOutcome | None], i: int) -> None:
        outcome = future.result()
        if outcome is None:  # the worker was stopped before it finished this log
            return
        done[i] = outcome  # a log already running when the run stopped still counts
        if progress is not None:
            progress.start(paths[i])
            progress.finish(outcome)

    with interrupt.deferred(), _shut_down_after(pool):
        try:
            for i, (path, name) in enumerate(zip(paths, names)):
                job = pool.submit(_worker_job, path, one, out, name, threads, incremental)
                pending[job] = i
            while pending:
                if interrupt.requested():
                    raise KeyboardInterrupt
                finished, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                for future in sorted(finished, key=lambda f: pending[f]):
                    i = pending.pop(future)
                    if future.cancelled():
                        continue
                    err = future.exception()
                    if err is not None and not isinstance(err, one_line_errors()):
                        # the worker itself failed (killed, out of memory, a result that
                        # cannot be sent back): that costs its log, as inside the worker
                        done[i] = BagOutcome.failed(paths[i], err, out, names[i])
                        if progress is not None:
                            progress.start(paths[i])
                            progress.finish(done[i])
                        continue
                    if err is not None:
                        if stop is None:  # the first stops the run: start no other log
                            stop = err
                            for rest in pending:
                                rest.cancel()
                        continue
                    collect(future, i)
        except KeyboardInterrupt as err:
            # stop now, not when the running logs end: each worker unwinds the log it is on
            # and says so; what came back whole is listed as done
            _wind_down(pool, list(pending))
            for future, i in sorted(pending.items(), key=lambda kv: kv[1]):
                if future.done() and not future.cancelled() and future.exception() is None:
                    collect(future, i)
            raise RunInterrupted([done[k] for k in sorted(done)]) from err
    if stop is not None:
        raise RunStopped(str(stop), [done[k] for k in sorted(done)]) from stop
    return [done[i] for i in range(len(paths))]


@contextlib.contextmanager
def _shut_down_after(pool: Any) -> Iterator[None]:
    """The pool is shut down however the run ends (a stopped run has cancelled its queue and
    ended its workers already; shutting down again is a no-op then)."""
    try:
        yield
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


POLL_S = 0.2  # how often the parallel run looks for a stop request (SIGINT, SIGTERM)
WIND_DOWN_S = 30.0  # how long stopped workers get to unwind before they are killed


def _worker_job(
    path: Path,
    cfg: AuditConfig,
    out: Path,
    name: str,
    threads: int,
    incremental: Incremental | None = None,
) -> BagOutcome | None:
    """`audit_and_write` in a --jobs worker; None when the run was stopped before the log was
    done (`audit.run.interrupt.run_stoppable`)."""
    from audit.run import interrupt

    return interrupt.run_stoppable(
        lambda: audit_and_write(
            path, cfg, out, name, torch_threads=threads, incremental=incremental
        )
    )


def _wind_down(pool: Any, running: Sequence[Any]) -> None:
    """Cancel the logs not started, tell each worker to stop (SIGTERM: it unwinds the log it
    is on, then answers every job with None) and wait for their answers; a pool that has not
    answered within WIND_DOWN_S is killed."""
    from concurrent.futures import wait

    workers = list((getattr(pool, "_processes", None) or {}).values())  # no public handle
    # cancelled here, not by shutdown's cancel_futures, which does it later in the pool's own
    # thread: a future cancelled that way never wakes `wait`
    started = [f for f in running if not f.cancel()]
    pool.shutdown(wait=False)
    for proc in workers:
        proc.terminate()
    if wait(started, timeout=WIND_DOWN_S).not_done:
        for proc in workers:
            proc.kill()
    for proc in workers:
        proc.join()
