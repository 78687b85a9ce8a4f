"""`audit explain RULE`: a rule's description, defaults, exceptions, parameters and text."""

from __future__ import annotations

from pathlib import Path

from datalog.errors import RuleError
from datalog.lint import Atom, ParsedRule
from datalog.pack import RulePack
from datalog.registry import list_packs, load_pack


def _depends(pack: RulePack, head: str) -> list[ParsedRule]:
    """The rules deriving `head` and everything they use, in file order."""
    needed, todo = set(), [head]
    while todo:
        pred = todo.pop()
        if pred in needed:
            continue
        needed.add(pred)
        for rule in pack.rules:
            if rule.head.pred == pred:
                todo.extend(b.pred for b in rule.body if isinstance(b, Atom))
    return [r for r in pack.rules if r.head.pred in needed]


def _find(rule_id: str, pack_path: str | None = None) -> tuple[RulePack, str]:
    pack_name, _, local = rule_id.partition(".")
    if pack_path is not None:  # a pack of a user's, by the path given to --rules
        pack = load_pack(Path(pack_path))
        if pack_name != pack.name or not local:
            ids = ", ".join(r.id for r in pack.rule_specs)
            raise RuleError(f"unknown rule {rule_id!r} in pack {pack.name} ({pack_path}): {ids}")
        return pack, local
    if pack_name in list_packs() and not local:  # a pack, not one of its rules
        ids = ", ".join(r.id for r in load_pack(pack_name).rule_specs)
        raise RuleError(f"{rule_id!r} is a rule pack; explain one of its rules: {ids}")
    if pack_name not in list_packs() or not local:
        raise RuleError(
            f"unknown rule {rule_id!r}; `audit list-rules` lists them (a rule of a pack of "
            "your own: `audit explain RULE --pack PATH`)"
        )
    return load_pack(pack_name), local


def explain_rule(rule_id: str, pack_path: str | None = None) -> str:
    """Plain text for a violation rule ("traffic_light.green_contradicted") or a sub-rule;
    `pack_path`: the .dl (or .toml) of a pack that is not registered."""
    pack, local = _find(rule_id, pack_path)
    spec = pack.rule(rule_id)
    sub = pack.subrule(local)
    if spec is None and sub is None:
        raise RuleError(f"unknown rule {rule_id!r} in pack {pack.name}")
    head = spec.head if spec else sub.head if sub else ""
    lines = [rule_id, "=" * len(rule_id), ""]
    if spec:
        lines += [
            spec.description,
            f"severity: {spec.severity.value}; "
            f"claimed {spec.claimed!r}, inferred {spec.inferred!r}",
            "",
        ]
    else:
        assert sub is not None
        lines += [sub.description, ""]
    rules = _depends(pack, head)
    used = {r.head.pred for r in rules}
    subs = [s for s in pack.subrules if s.head in used]
    if subs:
        lines.append("Defaults:")
        lines += [f"  {pack.name}.{s.id}: {s.description}" for s in subs]
    exceptions = [e for e in pack.exceptions if e.id in used]
    if exceptions:
        lines.append("Exceptions (abnormality predicates):")
        lines += [f"  {e.id}: {e.description}" for e in exceptions]
    if pack.param_specs:
        lines.append("Parameters:")
        lines += [
            f"  {p.name} = {pack.params[p.name]} {p.unit} (default {p.default}): {p.description}"
            for p in pack.param_specs
        ]
    lines += ["", f"Rules ({pack.path.name}, parameters substituted):"]
    lines += [f"  {r.line:3d}  {r.text}" for r in rules]
    return "\n".join(lines) + "\n"
