"""Errors of the top floor. The CLI maps each to one clear line and an exit code."""

from __future__ import annotations

import sys
from typing import Any


class AuditError(Exception):
    """Base of every error the CLI reports as one line (exit code 2)."""


class IngestError(AuditError):
    """A log cannot be read: names the file (and topic, where one is at fault)."""


class ConfigError(AuditError):
    """A config file, option or key is wrong: names the key and what is accepted."""


class SimulationError(AuditError):
    """The simulator cannot run (SUMO missing, unknown scenario, unwritable output)."""


class EvaluationError(AuditError):
    """A manifest or an evaluation output cannot be read or written: names the file."""


class RunStopped(AuditError):
    """An error that is the same for every log (config, rule pack, model) stopped a run of
    several logs; `outcomes` are those finished before it (`audit.run.runner.run_audit`)."""

    def __init__(self, message: str, outcomes: list[Any]) -> None:
        super().__init__(message)
        self.outcomes = outcomes


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM (a scheduler's time limit) stopped a run; `outcomes` are the logs
    finished before it, so the run's summary can still list them."""

    def __init__(self, outcomes: list[Any]) -> None:
        super().__init__()
        self.outcomes = outcomes


def one_line_errors() -> tuple[type[Exception], ...]:
    """The error types any floor raises for bad input, each reported as one line.

    The perception floor's `ModelError` is included only once `perception` has been imported:
    importing it to name the type would load torch (about 2 s) into runs that never use it,
    and where it was never imported, nothing can have raised it.
    """
    from datalog.errors import RuleError
    from reports.errors import ReportError

    types: list[type[Exception]] = [AuditError, RuleError, ReportError]
    perception_errors = sys.modules.get("perception.errors")
    if perception_errors is not None:
        types.append(perception_errors.ModelError)
    return tuple(types)
