"""Every line the CLI writes to a terminal goes through `for_terminal`.

Messages carry names from the logs (file, topic and type names) and from user packs; such a
name may hold ANSI/OSC escapes (a window title, a cleared screen) or a newline that splits
one error line in two. Control, format and separator characters are shown as backslash
escapes (`reports.escape.visible`), so each message stays one inert line.
"""

from __future__ import annotations

from reports.escape import visible


def for_terminal(text: object) -> str:
    """`text` as one line safe to print: no character in it acts on the terminal."""
    return visible(text)


def lines_for_terminal(text: object) -> str:
    """Text of several lines (`audit explain`): each line made safe, the newlines kept."""
    return "\n".join(for_terminal(line) for line in str(text).split("\n"))
