"""Rule packs: text rules (`<name>.dl`) beside their description (`<name>.toml`), by name.

The built-in packs are the pairs found in `datalog/packs/` (PACK_DIR): adding one is adding
its two files. A built-in pack names its evidence function in its TOML
(`[pack] builtin_evidence = NAME`, a key of `datalog.evidence.EVIDENCE`); a pack of a user's
borrows one with `[pack] evidence = NAME`. Packs elsewhere are registered under their name
(`register_pack`, `register_pack_folder`; a name taken is rejected). `load_pack` reads both
files, checks the parameters, substitutes `{param}` placeholders and lints the rules; every
fault is a RuleError naming the pack, the file and the key or line.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from datalog.errors import RuleError
from datalog.evidence import EVIDENCE, EVIDENCE_FIELDS
from datalog.lint import Atom, ParsedRule, lint_program, parse_program, render_program
from datalog.pack import (
    GENERIC_FIELDS,
    EvidenceFn,
    ExceptionSpec,
    FieldRule,
    ParamSpec,
    RuleInfo,
    RulePack,
    RuleSpec,
    SubRule,
)
from datalog.template import TemplateFault, fill_template, parse_template
from datalog.vocab import SIGNALS, Severity

PACK_DIR = Path(__file__).resolve().parent / "packs"

# The keys a pack's TOML may hold, per table (docs/rule-packs.md documents every one).
TOP_KEYS = frozenset({"pack", "params", "subrules", "exceptions", "rules"})
PACK_KEYS = frozenset(
    {
        "name",
        "description",
        "requires",
        "inferred",
        "text_fields",
        "evidence",
        "builtin_evidence",
        "error_kinds",
    }
)
PARAM_KEYS = frozenset({"default", "unit", "description"})
SUBRULE_KEYS = frozenset({"id", "head", "witness", "description", "clause"})
EXCEPTION_KEYS = frozenset({"id", "description"})
# what the last argument of a sub-rule's head names
WITNESSES = ("vehicle", "cluster", "light", "none")
RULE_KEYS = frozenset(
    {"id", "head", "severity", "claimed", "inferred", "description", "explanation"}
)


@dataclass(frozen=True)
class _Entry:
    folder: Path
    evidence: EvidenceFn | None


_REGISTRY: dict[str, _Entry] = {}


def register_pack(name: str, folder: Path | None = None) -> Callable[[EvidenceFn], EvidenceFn]:
    """Decorator registering pack `name` (files in `folder`) with its evidence function."""

    def decorate(fn: EvidenceFn) -> EvidenceFn:
        _add(name, folder or PACK_DIR, fn)
        return fn

    return decorate


def register_pack_folder(folder: str | Path) -> list[str]:
    """Register every `<name>.dl`/`<name>.toml` pair of a user folder (generic evidence)."""
    names = []
    for dl in sorted(Path(folder).glob("*.dl")):
        _add(dl.stem, dl.parent, None)
        names.append(dl.stem)
    return names


def _add(name: str, folder: Path, fn: EvidenceFn | None) -> None:
    entries = _entries()
    if name in entries:
        raise RuleError(f"rule pack {name!r} is already registered (from {entries[name].folder})")
    _REGISTRY[name] = _Entry(folder, fn)


def _builtin() -> dict[str, _Entry]:
    """The built-in packs: every `<name>.dl` of PACK_DIR (its `<name>.toml` beside it)."""
    return {dl.stem: _Entry(PACK_DIR, None) for dl in sorted(PACK_DIR.glob("*.dl"))}


def _entries() -> dict[str, _Entry]:
    return {**_builtin(), **_REGISTRY}


def _lenders() -> dict[str, EvidenceFn]:
    """The evidence functions a pack may name: the built-ins' and those registered with one."""
    registered = {n: e.evidence for n, e in _REGISTRY.items() if e.evidence is not None}
    return {**EVIDENCE, **registered}


def list_packs() -> list[str]:
    return sorted(_entries())


def load_pack(name: str | Path, params: Mapping[str, object] | None = None) -> RulePack:
    """Load a registered pack by name, or the pack at a `.dl`/`.toml` path."""
    entries = _entries()
    if isinstance(name, Path) or name.endswith((".dl", ".toml")) or "/" in name:
        path = Path(name)
        entry = entries.get(path.stem)
        fn = entry.evidence if entry and entry.folder == path.parent.resolve() else None
        return _load(path.stem, path.with_suffix(".dl"), path.with_suffix(".toml"), params, fn)
    entry = entries.get(name)
    if entry is None:
        raise RuleError(f"unknown rule pack {name!r}; known: {', '.join(sorted(entries))}")
    return _load(
        name, entry.folder / f"{name}.dl", entry.folder / f"{name}.toml", params, entry.evidence
    )


def _read(path: Path, pack: str) -> str:
    if path.exists() and not path.is_file():  # a FIFO would block the read, a device never end it
        raise RuleError(f"pack {pack}: {path} is not a regular file")
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise RuleError(f"pack {pack}: cannot read {path}: {err.strerror}") from err
    except UnicodeDecodeError as err:
        raise RuleError(f"pack {pack}: {path} is not UTF-8 text ({err.reason})") from err


def _table(data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise RuleError(f"{where}: [{key}] must be a table")
    return value


def _tables(data: Mapping[str, Any], key: str, where: str) -> list[Mapping[str, Any]]:
    """An array of tables (`[[key]]`), each entry checked to be a table."""
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
        raise RuleError(f"{where}: {key} must be an array of tables ([[{key}]])")
    return value


def _strs(data: Mapping[str, Any], key: str, where: str) -> tuple[str, ...]:
    value = data.get(key, ())
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        raise RuleError(f"{where}: key {key!r} must be a list of strings")
    return tuple(value)


def _str(data: Mapping[str, Any], key: str, where: str, default: str | None = None) -> str:
    value = data.get(key, default)
    if not isinstance(value, str):
        raise RuleError(f"{where}: key {key!r} must be a string")
    return value


def _known_keys(data: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise RuleError(f"{where}: unknown key {unknown[0]!r}; accepted: {sorted(allowed)}")


def _param_specs(meta: Mapping[str, Any], where: str) -> tuple[ParamSpec, ...]:
    specs = []
    for pname, spec in _table(meta, "params", where).items():
        at = f"{where} [params.{pname}]"
        if not isinstance(spec, Mapping):
            raise RuleError(f"{at}: must be a table with a default, unit and description")
        _known_keys(spec, set(PARAM_KEYS), at)
        default = spec.get("default")
        if type(default) is not int:
            raise RuleError(f"{at}: default must be an integer (cm, cm/s, counts)")
        specs.append(
            ParamSpec(pname, default, _str(spec, "unit", at), _str(spec, "description", at))
        )
    return tuple(specs)


def _resolve_params(
    pack: str, specs: Sequence[ParamSpec], given: Mapping[str, object] | None
) -> dict[str, int]:
    values = {s.name: s.default for s in specs}
    for key, value in (given or {}).items():
        if key not in values:
            raise RuleError(f"pack {pack}: unknown parameter {key!r}; known: {sorted(values)}")
        if type(value) is not int:
            raise RuleError(f"pack {pack}: parameter {key!r} must be an integer, got {value!r}")
        values[key] = value
    return values


def _substitute(pack: str, path: Path, text: str, params: Mapping[str, int]) -> str:
    """The .dl text with its `{param}` placeholders filled (datalog.template's grammar)."""
    try:
        parts = parse_template(text)
    except TemplateFault as fault:
        raise RuleError(
            f"pack {pack}, {path} line {fault.line}: bad placeholder {fault.token!r}: {fault.why}"
        ) from fault
    for is_field, name in parts:
        if is_field and name not in params:
            raise RuleError(f"pack {pack}, {path.name}: placeholder {{{name}}} is no parameter")
    return fill_template(text, params)


def _check_template(pack: str, where: str, template: str, allowed: set[str]) -> None:
    """A template is checked as the pack loads: every token in datalog.template's grammar,
    every field one the evidence fills."""
    try:
        parts = parse_template(template)
    except TemplateFault as fault:
        raise RuleError(
            f"pack {pack}, {where}: bad template token {fault.token!r}: {fault.why}"
        ) from fault
    bad = sorted(name for is_field, name in parts if is_field and name not in allowed)
    if bad:
        raise RuleError(
            f"pack {pack}, {where}: template field {{{bad[0]}}} is not an evidence "
            f"field; known: {sorted(allowed)}"
        )


def _borrowed_evidence(
    name: str, where: str, head: Mapping[str, Any], evidence: EvidenceFn | None, builtin: bool
) -> tuple[EvidenceFn | None, Mapping[str, FieldRule]]:
    """`[pack] evidence = "traffic_light"`: use that evidence function (a built-in pack names
    its own with `builtin_evidence`, read only in PACK_DIR: a copy elsewhere borrows it), with
    the sub-rules it fills each text field for (EVIDENCE_FIELDS; none known: every one)."""
    key = "evidence" if "evidence" in head or not builtin else "builtin_evidence"
    borrow = head.get(key)
    if borrow is None:
        return evidence, {}
    lenders = _lenders()
    fn = lenders.get(borrow) if isinstance(borrow, str) else None
    if fn is None:
        raise RuleError(
            f"pack {name}, {where} [pack]: {key} = {borrow!r} is no pack with an evidence "
            f"function; known: {', '.join(sorted(lenders))}"
        )
    fields = EVIDENCE_FIELDS.get(borrow, {}) if fn is EVIDENCE.get(borrow) else {}
    return fn, fields


def _signals_behind(rules: Sequence[ParsedRule], sub: SubRule) -> set[str]:
    """The predicates used positively by the rules that derive sub-rule `sub` (those of its
    head naming its id, or all of its head's where none does), through derived ones."""
    heads = {r.head.pred for r in rules}
    own = [r for r in rules if r.head.pred == sub.head and sub.id in r.head.args]
    todo = list(own or [r for r in rules if r.head.pred == sub.head])
    seen: set[str] = set()
    used: set[str] = set()
    while todo:
        rule = todo.pop()
        for atom in rule.body:
            if isinstance(atom, Atom) and not atom.negated:
                used.add(atom.pred)
                if atom.pred in heads and atom.pred not in seen:
                    seen.add(atom.pred)
                    todo += [r for r in rules if r.head.pred == atom.pred]
    return used


def _check_filled(
    pack: str,
    toml: Path,
    lender: str,
    fields: Mapping[str, FieldRule],
    rules: Sequence[ParsedRule],
    subrules: Sequence[SubRule],
    specs: Sequence[RuleSpec],
) -> None:
    """Every text field a template uses is one the evidence function fills for the sub-rules
    that template is filled for (a sub-rule's clause for that sub-rule, a rule's explanation
    for every sub-rule: it may read any of them): the sub-rule's rules use the signal the
    field is read from. Otherwise the finding would read "?"."""

    def used(template: str) -> list[str]:
        return [n for is_field, n in parse_template(template) if is_field and n in fields]

    checks = [(f"[[subrules]] {s.id} clause", s.clause, [s]) for s in subrules]
    checks += [(f"[[rules]] {r.id} explanation", r.explanation, list(subrules)) for r in specs]
    for where, template, subs in checks:
        for name in used(template):
            for sub in subs:
                signal = fields[name].reads(sub)
                if signal is not None and signal in _signals_behind(rules, sub):
                    continue
                why = f"; the rules of {sub.id} do not use {signal}" if signal else ""
                raise RuleError(
                    f"pack {pack}, {toml.name} {where}: field {{{name}}} is not filled for "
                    f"sub-rule {sub.id!r}: evidence {lender!r} reads it {fields[name].said}"
                    f"{why}"
                )


def _load(
    name: str,
    dl_path: Path,
    toml_path: Path,
    given: Mapping[str, object] | None,
    evidence: EvidenceFn | None,
) -> RulePack:
    where = toml_path.name
    try:
        meta = tomllib.loads(_read(toml_path, name))
    except tomllib.TOMLDecodeError as err:
        raise RuleError(f"pack {name}, {where}: {err}") from err
    _known_keys(meta, set(TOP_KEYS), f"pack {name}, {where}")
    head = _table(meta, "pack", where)
    _known_keys(head, set(PACK_KEYS), f"pack {name}, {where} [pack]")
    builtin = dl_path.parent.resolve() == PACK_DIR
    evidence, filled = _borrowed_evidence(name, where, head, evidence, builtin)
    requires = _strs(head, "requires", f"pack {name}, {where} [pack]")
    for pred in requires:
        if pred not in SIGNALS:
            raise RuleError(
                f"pack {name}, {where}: required predicate {pred!r} is not a signal "
                "of datalog.vocab.SIGNALS"
            )
    specs = _param_specs(meta, f"pack {name}, {where}")
    params = _resolve_params(name, specs, given)
    source = _read(dl_path, name)
    program = _substitute(name, dl_path, source, params)
    rules = parse_program(name, dl_path.name, program)
    signal_args = {n: p.args for n, p in SIGNALS.items()}
    arities = lint_program(name, dl_path.name, rules, signal_args, set(requires))
    text_fields = _strs(head, "text_fields", f"pack {name}, {where} [pack]")
    if evidence is None and set(text_fields) - GENERIC_FIELDS:
        lenders = ", ".join(sorted(_lenders()))
        raise RuleError(
            f"pack {name}, {where}: text_fields {sorted(set(text_fields) - GENERIC_FIELDS)} "
            "need an evidence function; a user pack can borrow a built-in one with "
            f"[pack] evidence = NAME ({lenders})"
        )
    allowed = set(text_fields) | GENERIC_FIELDS
    at = f"pack {name}, {where}"
    subrules = tuple(_subrule(name, toml_path, s, allowed) for s in _tables(meta, "subrules", at))
    exceptions = tuple(_exception(name, where, e) for e in _tables(meta, "exceptions", at))
    rule_specs = tuple(_rule_spec(name, toml_path, r, allowed) for r in _tables(meta, "rules", at))
    if filled:
        lender = str(head.get("evidence", head.get("builtin_evidence")))
        _check_filled(name, toml_path, lender, filled, rules, subrules, rule_specs)
    inferred = head.get("inferred")
    _check_declared(name, where, arities, subrules, exceptions, rule_specs, inferred)
    return RulePack(
        name=name,
        description=_str(head, "description", where, ""),
        path=dl_path,
        program=render_program(rules),
        rules=tuple(rules),
        requires=requires,
        params=params,
        param_specs=specs,
        subrules=subrules,
        exceptions=exceptions,
        rule_specs=rule_specs,
        inferred=inferred,
        text_fields=text_fields,
        arities=arities,
        evidence=evidence,
        source_text=source,
        error_kinds=_strs(head, "error_kinds", f"pack {name}, {where} [pack]"),
    )


def _exception(pack: str, where: str, data: Mapping[str, Any]) -> ExceptionSpec:
    _known_keys(data, set(EXCEPTION_KEYS), f"pack {pack}, {where} [[exceptions]]")
    return ExceptionSpec(_str(data, "id", where), _str(data, "description", where, ""))


def _subrule(pack: str, toml: Path, data: Mapping[str, Any], allowed: set[str]) -> SubRule:
    at = f"{toml.name} [[subrules]]"
    _known_keys(data, set(SUBRULE_KEYS), f"pack {pack}, {at}")
    sub = SubRule(
        id=_str(data, "id", at),
        head=_str(data, "head", at),
        witness=_str(data, "witness", at, "none"),
        description=_str(data, "description", at, ""),
        clause=_str(data, "clause", at, ""),
    )
    if sub.witness not in WITNESSES:
        raise RuleError(
            f"pack {pack}, {at} {sub.id}: witness = {sub.witness!r}; one of {', '.join(WITNESSES)}"
        )
    _check_template(pack, f"{toml} [[subrules]] {sub.id} clause", sub.clause, allowed)
    return sub


def _rule_spec(pack: str, toml: Path, data: Mapping[str, Any], allowed: set[str]) -> RuleSpec:
    at = f"{toml.name} [[rules]]"
    _known_keys(data, set(RULE_KEYS), f"pack {pack}, {at}")
    rule_id = _str(data, "id", at)
    if not rule_id.startswith(f"{pack}."):
        raise RuleError(f"pack {pack}, {at}: rule id {rule_id!r} must start with '{pack}.'")
    try:
        severity = Severity(_str(data, "severity", at, "warning"))
    except ValueError as err:
        raise RuleError(
            f"pack {pack}, {at} {rule_id}: severity must be one of {[s.value for s in Severity]}"
        ) from err
    spec = RuleSpec(
        id=rule_id,
        head=_str(data, "head", at),
        severity=severity,
        claimed=_str(data, "claimed", at),
        inferred=_str(data, "inferred", at),
        description=_str(data, "description", at, ""),
        explanation=_str(data, "explanation", at),
    )
    _check_template(pack, f"{toml} [[rules]] {rule_id} explanation", spec.explanation, allowed)
    return spec


def _check_declared(
    pack: str,
    where: str,
    arities: Mapping[str, int],
    subrules: Sequence[SubRule],
    exceptions: Sequence[ExceptionSpec],
    rules: Sequence[RuleSpec],
    inferred: object,
) -> None:
    """The heads the toml names exist in the .dl with the arity the reasoning expects."""

    def need(pred: str, arity: int | None, what: str) -> None:
        if pred not in arities:
            raise RuleError(f"pack {pack}, {where}: {what} {pred!r} is not derived in the .dl")
        if arity is not None and arities[pred] != arity:
            raise RuleError(
                f"pack {pack}, {where}: {what} {pred!r} must take {arity} arguments "
                f"(it takes {arities[pred]})"
            )

    for rule in rules:
        need(rule.head, 4, f"rule {rule.id} head")
    for sub in subrules:
        need(sub.head, None, f"sub-rule {sub.id} head")
    for exc in exceptions:
        need(exc.id, None, "exception")
    if inferred is not None:
        if not isinstance(inferred, str):
            raise RuleError(f"pack {pack}, {where}: [pack] inferred must be a predicate name")
        need(inferred, 2, "inferred")


def list_rules() -> list[RuleInfo]:
    """Every violation rule of every registered pack, with default parameters."""
    infos: list[RuleInfo] = []
    for name in list_packs():
        pack = load_pack(name)
        infos.extend(RuleInfo(r.id, name, r.severity, r.description) for r in pack.rule_specs)
    return infos
