"""Errors of the top floor. The CLI maps each to one clear line and an exit code."""

from __future__ import annotations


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
