"""Translate a rule pack's pyDatalog text into ASP (clingo), so both engines run the same rules.

Only the subset the packs use: `head <= lit & lit & ~lit & (X op Y)`, quoted strings, ints.
"""

from __future__ import annotations

import re

_COMPARISON = re.compile(r"^\((.+?)\s*(==|!=|<=|>=|<|>)\s*(.+)\)$")


def _literal(text: str) -> str:
    text = text.strip()
    m = _COMPARISON.match(text)
    if m:
        left, op, right = m.groups()
        return f"{left.strip()} {'=' if op == '==' else op} {right.strip()}"
    if text.startswith("~"):
        return "not " + text[1:].strip()
    return text


def _split_body(body: str) -> list[str]:
    parts, depth, cur = [], 0, []
    for ch in body:
        depth += ch == "("
        depth -= ch == ")"
        if ch == "&" and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p for p in (s.strip() for s in parts) if p]


def to_asp(program: str) -> str:
    out = []
    for raw in program.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        head, sep, body = line.partition("<=")
        if not sep:
            raise ValueError(f"not a rule: {raw!r}")
        lits = ", ".join(_literal(p) for p in _split_body(body))
        out.append(f"{head.strip()} :- {lits}.")
    return re.sub(r"'([^']*)'", r'"\1"', "\n".join(out)) + "\n"
