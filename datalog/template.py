"""The one template grammar of a rule pack: plain text with `{name}` fields.

A pack's explanation templates (`[[rules]] explanation`, `[[subrules]] clause`) and the
parameter placeholders of its `.dl` are filled from a fixed set of named values and nothing
else. `{name}` (a plain identifier the caller allows) is a field, `{{` and `}}` are literal
braces, and every other brace is an error: no format specs (`{claimed:>50000000}` would
write 100 MB), no conversions (`!r`), no attribute access or indexing (`{x.__class__}`,
`{x[0]}`), no positional `{}`. Python's `str.format` is never called on pack text.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Mapping

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
# a field, an escaped brace, or the start of anything else a brace begins
_TOKEN = re.compile(r"\{\{|\}\}|\{[^{}]*\}?|\}")


class TemplateFault(Exception):
    """What is wrong with a template: the offending token and its 1-based line."""

    def __init__(self, token: str, line: int, why: str) -> None:
        super().__init__(token, line, why)
        self.token, self.line, self.why = token, line, why

    def __str__(self) -> str:
        return f"line {self.line}: {self.why}: {self.token!r}"


Part = tuple[bool, str]  # (is a field, the field's name or the literal text)


def parse_template(text: str, allowed: Collection[str] | None = None) -> tuple[Part, ...]:
    """The literal runs and fields of `text`; TemplateFault at the first token outside the
    grammar, or the first field not in `allowed` (None: any plain name)."""
    parts: list[Part] = []
    at = 0
    for match in _TOKEN.finditer(text):
        if match.start() > at:
            parts.append((False, text[at : match.start()]))
        at = match.end()
        token = match.group()
        if token in ("{{", "}}"):
            parts.append((False, token[0]))
            continue
        line = text.count("\n", 0, match.start()) + 1
        name = token[1:-1]
        if token == "}":
            raise TemplateFault(token, line, "a lone '}' (write '}}' for a brace)")
        if not token.endswith("}"):
            raise TemplateFault(token, line, "an unclosed '{' (write '{{' for a brace)")
        if not _NAME.fullmatch(name):
            raise TemplateFault(
                token,
                line,
                "only plain {name} fields are allowed (no format spec, conversion, "
                "attribute access, indexing or positional field)",
            )
        if allowed is not None and name not in allowed:
            raise TemplateFault(token, line, f"unknown field; known: {sorted(allowed)}")
        parts.append((True, name))
    if at < len(text):
        parts.append((False, text[at:]))
    return tuple(parts)


def fill_template(text: str, values: Mapping[str, object]) -> str:
    """`text` with each `{name}` replaced by `str(values[name])`; TemplateFault if a field
    is outside the grammar or has no value."""
    return "".join(
        str(values[value]) if is_field else value
        for is_field, value in parse_template(text, values)
    )
