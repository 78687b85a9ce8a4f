"""The types of a rule pack: what `datalog.registry` loads from a pack's two files, and what
an evidence function (`datalog.evidence`) takes and returns."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from datalog.lint import ParsedRule
from datalog.vocab import Severity

# Fields every explanation template may use besides the pack's own text_fields
# (start_s / end_s: seconds from the log's first frame, one decimal, e.g. "15.4").
GENERIC_FIELDS = frozenset(
    {
        "claimed",
        "inferred",
        "first_frame",
        "last_frame",
        "frames",
        "source",
        "rule_id",
        "reasons",
        "start_s",
        "end_s",
    }
)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: int
    unit: str
    description: str


@dataclass(frozen=True)
class SubRule:
    """A default that supports a violation: `head(F, ..., id, Witness)` rows name it."""

    id: str  # the constant in heads, e.g. "red_queue"; its full id is "<pack>.<id>"
    head: str
    witness: str  # vehicle | cluster | light | none
    description: str
    clause: str  # template for the explanation's reasons


@dataclass(frozen=True)
class ExceptionSpec:
    id: str  # the abnormality predicate
    description: str


@dataclass(frozen=True)
class RuleSpec:
    """A violation rule: its head is `head(F, S, Sub, Witness)`."""

    id: str  # "<pack>.<name>"
    head: str
    severity: Severity
    claimed: str
    inferred: str
    description: str
    explanation: str


@dataclass(frozen=True)
class RuleInfo:
    """What `audit list-rules` shows for one rule."""

    rule_id: str
    pack: str
    severity: Severity
    description: str


@dataclass(frozen=True)
class Support:
    """Evidence of one incident, built from its witnesses by the pack's evidence function."""

    evidence: dict[str, object]  # JSON-able
    text: dict[str, str]  # values of the pack's text_fields for the templates
    weight: float  # mean number of independent vehicles supporting each frame


@dataclass(frozen=True)
class FieldRule:
    """Where an evidence function (datalog.evidence) reads one text field from for a sub-rule:
    the signal whose facts at the firing frame fill it, or None where it is never filled."""

    reads: Callable[[SubRule], str | None]
    said: str  # the same in words, for the loader's error: "from ego_proceeds, for ..."


# (witness rows (F, Sub, W), facts indexed by predicate then first argument) -> Support
FactIndex = Mapping[str, Mapping[int | str, Sequence[tuple[int | str, ...]]]]
EvidenceFn = Callable[[Sequence[tuple[int, str, int | str]], FactIndex], Support]


@dataclass(frozen=True)
class RulePack:
    name: str
    description: str
    path: Path  # the .dl file
    program: str  # the parsed rules written back (datalog.lint.render_program)
    rules: tuple[ParsedRule, ...]
    requires: tuple[str, ...]
    params: Mapping[str, int]
    param_specs: tuple[ParamSpec, ...]
    subrules: tuple[SubRule, ...]
    exceptions: tuple[ExceptionSpec, ...]
    rule_specs: tuple[RuleSpec, ...]
    inferred: str | None  # derived (F, State) predicate: the inferred state per frame
    text_fields: tuple[str, ...]
    arities: Mapping[str, int] = field(default_factory=dict)  # derived predicate -> arity
    evidence: EvidenceFn | None = None
    source_text: str = ""  # the .dl text before substitution
    # the kinds of injected error (`audit simulate` manifests) `audit eval` scores it against
    error_kinds: tuple[str, ...] = ()

    def subrule(self, sub_id: str) -> SubRule | None:
        return next((s for s in self.subrules if s.id == sub_id), None)

    def rule(self, rule_id: str) -> RuleSpec | None:
        return next((r for r in self.rule_specs if r.id == rule_id), None)
