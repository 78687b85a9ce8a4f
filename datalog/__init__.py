"""Reasoning floor: facts in, findings out. The only code that imports pyDatalog."""

from __future__ import annotations

from datalog.errors import RuleError
from datalog.explain import explain_rule
from datalog.incidents import build_findings, frame_verdicts, incidents
from datalog.pack import RuleInfo, RulePack
from datalog.reason import Derivations, PackDerivation, ReasonStats, Violation, reason
from datalog.registry import (
    list_packs,
    list_rules,
    load_pack,
    register_pack,
    register_pack_folder,
)

__all__ = [
    "Derivations",
    "PackDerivation",
    "ReasonStats",
    "RuleError",
    "RuleInfo",
    "RulePack",
    "Violation",
    "build_findings",
    "explain_rule",
    "frame_verdicts",
    "incidents",
    "list_packs",
    "list_rules",
    "load_pack",
    "reason",
    "register_pack",
    "register_pack_folder",
]
