"""Text from a log (topic, type and file names, error notes) made inert for each output.

A name in a log is data: it may hold ANSI/OSC escapes, newlines, `<img src=x onerror=...>`,
`|`, `]` or `)`. Every writer of markdown puts such text through one of these helpers, and the
terminal's lines (`audit.cli.terminal`) through `visible`:

- `visible`: control, format (bidi overrides, zero-width) and separator characters, and the
  undecodable bytes of a file name, as backslash escapes (`\\x1b`, `\\n`, `\\u202e`);
- `md_text`: running text or a table cell: `visible`, then every character markdown or HTML
  would act on backslash-escaped (CommonMark escapes any ASCII punctuation);
- `md_code`: a code span whose fence no backtick in the text can close;
- `md_link_target`: a relative link's target, percent-encoded, in angle brackets.
"""

from __future__ import annotations

import os
import re
import unicodedata
from pathlib import PurePath
from urllib.parse import quote

# Cc: C0, DEL, C1; Cf: format (bidi overrides, zero-width joiners); Cs: lone surrogates (the
# undecodable bytes of a file name); Zl, Zp: line and paragraph separators
_HIDDEN = frozenset({"Cc", "Cf", "Cs", "Zl", "Zp"})
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape_char(ch: str) -> str:
    if ch in _NAMED:
        return _NAMED[ch]
    code = ord(ch)
    if 0xDC80 <= code <= 0xDCFF:  # os.fsdecode's stand-in for an undecodable byte
        return f"\\x{code - 0xDC00:02x}"
    if code <= 0xFF:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code <= 0xFFFF else f"\\U{code:08x}"


def visible(text: object) -> str:
    """`text` on one line, every character that would act on a terminal or hide itself
    shown as a backslash escape."""
    return "".join(
        _escape_char(ch) if unicodedata.category(ch) in _HIDDEN else ch for ch in str(text)
    )


# what markdown or HTML acts on anywhere in a line (`_` only at a word's edge, below)
_MD_ANYWHERE = frozenset("\\`*[]<>&#!|~")
# a list item, numbered item or setext underline begins so: a marker, then a blank or the end
_LINE_START = re.compile(r"^( *)([-+]|=+|\d{1,9}[.)])(?=[ \t]|$)")


def md_text(value: object) -> str:
    """`value` as inert markdown text, safe in running text, a list item, a heading and a
    table cell: no HTML, link, emphasis, code or cell break can come out of it."""
    text = visible(value)
    out = []
    for i, ch in enumerate(text):
        if ch in _MD_ANYWHERE:
            out.append("\\" + ch)
        elif ch == "_" and not (_alnum(text, i - 1) and _alnum(text, i + 1)):
            out.append("\\_")  # inside a word (ego_odometry) `_` is never emphasis
        else:
            out.append(ch)
    escaped = "".join(out)
    # a list marker, quote, heading underline or numbered item at the start of a line
    escaped = _LINE_START.sub(lambda m: m.group(1) + _escape_marker(m.group(2)), escaped)
    stripped = escaped.lstrip(" ")
    # leading spaces could make an indented code block: keep them as entities
    return "&#32;" * (len(escaped) - len(stripped)) + stripped


def _alnum(text: str, i: int) -> bool:
    return 0 <= i < len(text) and text[i].isalnum()


def _escape_marker(marker: str) -> str:
    if marker[0].isdigit():  # a backslash escapes punctuation only: `1\.`, not `\1.`
        return marker[:-1] + "\\" + marker[-1]
    return "\\" + marker


def md_code(value: object) -> str:
    """`value` as an inline code span: a fence longer than any backtick run inside it."""
    text = visible(value)
    if not text:
        return '""'
    longest = max((len(run) for run in re.findall(r"`+", text)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def md_link_target(target: PurePath | str) -> str:
    """A link target for `[label](...)`: every byte but letters, digits and `-._~/`
    percent-encoded, in angle brackets, so any file name survives as one link."""
    return "<" + quote(os.fsencode(str(target)), safe="/") + ">"
