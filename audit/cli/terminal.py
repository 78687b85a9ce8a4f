"""Every line the CLI writes to a terminal goes through `for_terminal`.

Messages carry names from the logs (file, topic and type names) and from user packs; such a
name may hold ANSI/OSC escapes (a window title, a cleared screen) or a newline that splits
one error line in two. Control, format and separator characters are shown as backslash
escapes, so each message stays one inert line. (The same rule as `reports.escape.visible`,
kept here so that the CLI's first imports stay light: a stop signal is handled from the
start, and `audit --help` loads no pandas.)
"""

from __future__ import annotations

import unicodedata

# Cc: C0, DEL, C1; Cf: format (bidi overrides, zero-width); Cs: lone surrogates (the
# undecodable bytes of a file name); Zl, Zp: line and paragraph separators
_HIDDEN = frozenset({"Cc", "Cf", "Cs", "Zl", "Zp"})
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(ch: str) -> str:
    if ch in _NAMED:
        return _NAMED[ch]
    code = ord(ch)
    if 0xDC80 <= code <= 0xDCFF:  # os.fsdecode's stand-in for an undecodable byte
        return f"\\x{code - 0xDC00:02x}"
    if code <= 0xFF:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code <= 0xFFFF else f"\\U{code:08x}"


def for_terminal(text: object) -> str:
    """`text` as one line safe to print: no character in it acts on the terminal."""
    return "".join(_escape(c) if unicodedata.category(c) in _HIDDEN else c for c in str(text))


def lines_for_terminal(text: object) -> str:
    """Text of several lines (`audit explain`): each line made safe, the newlines kept."""
    return "\n".join(for_terminal(line) for line in str(text).split("\n"))
