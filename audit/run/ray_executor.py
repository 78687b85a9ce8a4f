"""`audit run --executor ray`: the per-log unit (`audit_and_write`) as Ray tasks.

Each log is one task with its own CPU and memory request. Only the log's path goes to the
task, never its bytes: the worker reads the log where it lies (a path every node sees the same
way, such as a shared mount) and writes the log's folder under `--out` itself, exactly as the
local executor does, so the outputs are the same. What comes back to the driver is the
`BagOutcome`, from which it writes `run-summary.json` and `index.md`.

A task whose worker died (killed, out of memory, its node lost) runs again, up to
`RETRIES` times; a log that failed on its own input is an outcome, never an exception, and so
never retried. A config, rule-pack or model error stops the run as it does locally.
SIGINT and SIGTERM cancel every task not yet done (a running one unwinds as under Ctrl-C, so
its temp folder goes); the logs that came back whole are listed as done.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import socket
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from audit.config import AuditConfig
from audit.errors import ConfigError, RunInterrupted, RunStopped, one_line_errors
from audit.ingest.container import brief
from audit.run.fingerprint import Incremental
from audit.run.runner import BagOutcome, ProgressSink, audit_and_write, output_names

RETRIES = 2  # how often a task whose worker died runs again before its log counts as failed
POLL_S = 0.2  # how often the driver looks for finished logs and for a stop request
CANCEL_WAIT_S = 30.0  # how long cancelled tasks get to unwind before they are killed
TASK_NAME = "audit_log"  # a running task's process title is `ray::audit_log`
AGENT_WAIT_MS = (
    300_000  # a local Ray's wait for its agents to start (RAY_agent_register_timeout_ms)
)
INSTALL_HINT = "pip install -c constraints.txt 'commonsense-audit[ray]'"


@dataclass(frozen=True)
class RayOptions:
    """How the run uses Ray: where the cluster is and what each log's task asks for."""

    address: str | None = None  # None: RAY_ADDRESS, else a Ray started on this machine
    cpus_per_log: float = 1.0
    memory_per_log_gib: float | None = None  # None: no memory request
    log_timeout_s: float | None = None  # None: no time limit per log
    retries: int = RETRIES


def import_ray() -> Any:
    """The `ray` module, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ConfigError(
            f"--executor ray: Ray is not installed in this environment; install it with "
            f"{INSTALL_HINT}, or use --executor local"
        ) from err
    return ray


class RayExecutor:
    """A connection to a Ray cluster (or a Ray started here) that audits logs on it."""

    def __init__(self, ray: Any, options: RayOptions, started_here: bool) -> None:
        self.ray = ray
        self.options = options
        self.started_here = started_here

    @classmethod
    def connect(cls, options: RayOptions) -> RayExecutor:
        """Connect to the cluster at `options.address`, or reuse the Ray this process already
        runs (`ray.init` done by the caller); a cluster that cannot be reached is one
        ConfigError naming the address."""
        ray = import_ray()
        if ray.is_initialized():
            return cls(ray, options, started_here=False)
        if options.address not in (None, "auto"):
            _check_reachable(options.address)  # ray.init would retry an unreachable one forever
        kwargs: dict[str, Any] = {"logging_level": "ERROR", "log_to_driver": False}
        if options.address is None and not os.environ.get("RAY_ADDRESS"):
            kwargs["include_dashboard"] = False  # a Ray of our own: nobody looks at it
            # on a busy machine the raylet gave up on its agents after Ray's default wait and
            # crashed (seen at a load of 20 on 2 cores); the wait is Ray's own config key
            os.environ.setdefault("RAY_agent_register_timeout_ms", str(AGENT_WAIT_MS))
        # ray.init sets a SIGTERM handler that exits on the spot; the run's own handler
        # (audit.run.interrupt) must stay, so that a stop still writes the run's summary
        previous = signal.getsignal(signal.SIGTERM)
        try:
            ray.init(address=options.address, **kwargs)
        except Exception as err:  # ray.init raises bare Exception too (a start that timed out)
            where = options.address or os.environ.get("RAY_ADDRESS")
            if where is None:
                raise ConfigError(
                    f"--executor ray: cannot start a local Ray ({brief(err)}); try again, or "
                    "start one with `ray start --head` and give --ray-address auto"
                ) from err
            raise ConfigError(
                f"--ray-address {where}: cannot connect to a Ray cluster ({brief(err)}); "
                "start one (`ray start --head`) or give its address as HOST:PORT"
            ) from err
        finally:
            with contextlib.suppress(ValueError, TypeError):  # off the main thread
                signal.signal(signal.SIGTERM, previous)
        return cls(ray, options, started_here=True)

    def close(self) -> None:
        """Disconnect; a Ray started by `connect` is shut down with it."""
        if self.started_here:
            self.ray.shutdown()

    def run(
        self,
        paths: Sequence[Path],
        cfg: AuditConfig,
        out: Path,
        progress: ProgressSink | None = None,
        *,
        names: Sequence[str] | None = None,
        incremental: Incremental | None = None,
    ) -> list[BagOutcome]:
        """Audit every log as a Ray task; the outcomes come back in the order of `paths`, as
        `audit.run.runner.run_audit` returns them, and it raises what that raises
        (`RunStopped`, `RunInterrupted`). `names` and `incremental` as for `run_audit`: each
        log's identity, and the pass over logs whose last result still stands."""
        from audit.run import interrupt

        ray, opts = self.ray, self.options
        names = output_names(paths) if names is None else list(names)
        one = dataclasses.replace(cfg, workers=1)  # the logs are the parallel unit
        threads = max(1, int(opts.cpus_per_log))
        resources: dict[str, Any] = {"num_cpus": opts.cpus_per_log}
        if opts.memory_per_log_gib is not None:
            resources["memory"] = int(opts.memory_per_log_gib * 2**30)
        task = ray.remote(_audit_log).options(
            name=TASK_NAME,
            max_retries=opts.retries,
            retry_exceptions=False,  # a log's own failure is an outcome, never retried
            **resources,
        )
        cwd = os.getcwd()  # relative paths mean the same on a worker of this machine
        cfg_ref = ray.put(one)  # once in the object store, not once per task
        done: dict[int, BagOutcome] = {}
        stop: BaseException | None = None
        pending: dict[Any, int] = {}

        def finished(ref: Any, i: int) -> None:
            nonlocal stop
            try:
                outcome = ray.get(ref)
            except Exception as err:
                cause = getattr(err, "cause", None) or err
                if isinstance(cause, one_line_errors()):
                    if stop is None:  # the first stops the run: start no other log
                        stop = cause
                        for rest in pending:
                            ray.cancel(rest)
                    return
                if isinstance(err, ray.exceptions.TaskCancelledError) or isinstance(
                    cause, KeyboardInterrupt
                ):  # cancelled, or its worker had Ctrl-C too (the terminal's whole group)
                    return
                outcome = _died(paths[i], err, opts.retries)
            done[i] = dataclasses.replace(outcome, path=paths[i])
            if progress is not None:
                progress.start(paths[i])
                progress.finish(done[i])

        with interrupt.deferred():
            try:
                for i, (path, name) in enumerate(zip(paths, names)):
                    ref = task.remote(
                        path, cfg_ref, out, name, cwd, threads, opts.log_timeout_s, incremental
                    )
                    pending[ref] = i
                while pending:
                    if interrupt.requested():
                        raise KeyboardInterrupt
                    ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                    if ready:  # and whatever else is ready by now, in the order of the logs
                        ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=0)
                    for ref in sorted(ready, key=lambda r: pending[r]):
                        finished(ref, pending.pop(ref))
            except KeyboardInterrupt as err:
                self._cancel(list(pending))
                for ref, i in sorted(pending.items(), key=lambda kv: kv[1]):
                    if _is_ready(ray, ref):  # a log that ended before the cancel reached it
                        finished(ref, i)
                raise RunInterrupted([done[k] for k in sorted(done)]) from err
        if stop is not None:
            raise RunStopped(str(stop), [done[k] for k in sorted(done)]) from stop
        return [done[i] for i in range(len(paths))]

    def _cancel(self, refs: list[Any]) -> None:
        """Cancel the tasks: one not started never runs, a running one unwinds (Ray raises
        KeyboardInterrupt in it); one that has not ended within CANCEL_WAIT_S is killed."""
        ray = self.ray
        for ref in refs:
            ray.cancel(ref)
        if not refs:
            return
        _, stuck = ray.wait(refs, num_returns=len(refs), timeout=CANCEL_WAIT_S)
        for ref in stuck:
            ray.cancel(ref, force=True)


CONNECT_TIMEOUT_S = 10.0


def _check_reachable(address: str) -> None:
    """A HOST:PORT that answers no TCP connection within CONNECT_TIMEOUT_S is a ConfigError
    (a `ray://` client address is left to Ray)."""
    if "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(f"--ray-address {address}: expected auto or HOST:PORT")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), CONNECT_TIMEOUT_S):
            pass
    except OSError as err:
        raise ConfigError(
            f"--ray-address {address}: no Ray cluster answers there ({err.strerror or err}); "
            "start one (`ray start --head`) or give the head node's GCS address"
        ) from err


def _is_ready(ray: Any, ref: Any) -> bool:
    ready, _ = ray.wait([ref], timeout=0)
    return bool(ready)


def _died(path: Path, err: BaseException, retries: int) -> BagOutcome:
    """The outcome of a log whose task never came back: its worker died on every try, or
    the task failed outside the audit (a result that could not be sent back)."""
    kind = type(err).__name__
    first = str(err).strip().splitlines()[0] if str(err).strip() else kind
    line = f"{path}: the Ray task auditing it failed after {retries + 1} tries ({kind}: {first})"
    return BagOutcome(path, None, error=line, error_type=kind)


# --- in a Ray worker ------------------------------------------------------------------------


class LogTimeLimit(BaseException):
    """A log's time limit passed. A BaseException, as KeyboardInterrupt is: it unwinds the
    audit (a report writer's temp folder goes with it) past `audit_and_write`'s handler, which
    would take any Exception for a bug."""


def _audit_log(
    path: Path,
    cfg: AuditConfig,
    out: Path,
    name: str,
    cwd: str,
    threads: int,
    timeout_s: float | None,
    incremental: Incremental | None = None,
) -> BagOutcome:
    """One log in a Ray worker: `audit_and_write`, within the log's time limit."""
    if os.path.isdir(cwd):  # the driver's machine, or a node that mounts the same path
        os.chdir(cwd)
    try:
        with _time_limit(timeout_s):
            outcome = audit_and_write(
                path, cfg, out, name, torch_threads=threads, incremental=incremental
            )
            return _light(outcome)
    except LogTimeLimit:
        return BagOutcome(
            path,
            None,
            error=f"{path}: not audited within the time limit of {timeout_s:g} s "
            "(--log-timeout); raise it, or look at what makes this log slow",
            error_type="TimeLimit",
        )


def _light(outcome: BagOutcome) -> BagOutcome:
    """The outcome without what only the log's folder (its per-frame verdicts, the pictures'
    scenes) or `audit eval` (`light_eval`) needs: the folder is written by now, and a fleet's
    driver keeps every outcome for the run's summary."""
    result = outcome.result
    if result is None:
        return outcome
    report = dataclasses.replace(result.report, verdicts=(), scenes={})
    return dataclasses.replace(
        outcome, result=dataclasses.replace(result, report=report, light_eval=None)
    )


@contextlib.contextmanager
def _time_limit(seconds: float | None) -> Iterator[None]:
    """Raise LogTimeLimit in this thread after `seconds` (a Ray task runs on its worker's
    main thread, where SIGALRM is handled)."""
    if seconds is None:
        yield
        return

    def expired(signum: int, frame: FrameType | None) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)
        raise LogTimeLimit

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
