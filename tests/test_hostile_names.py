"""Names from a log are data in every output: the terminal, report.md, index.md, eval.md.

A log's file name and topic names hold what a hostile recording could: an OSC window title,
a screen clear, a bell, a newline, HTML with a script hook, and the characters that close a
markdown table cell, link text or link target.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from urllib.parse import unquote

import pytest
from bagfactory import BagSpec, write_bag

from audit.cli import main
from audit.ingest.tables import DEFAULT_TOPICS, Role
from reports.escape import md_code, md_link_target, md_text, visible

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_bags" / "town_grid_100.bag"

# what a name may carry: OSC title, clear screen, bell, newline, bidi override, HTML, `|])(`
HOSTILE = "a\x1b]0;pwned\x07\x1b[2J\nb\u202e<img src=x onerror=alert(1)>|c]d)(e*_f_`g"
CONTROLS = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _unescaped(text: str, ch: str) -> list[int]:
    """Offsets of `ch` in markdown `text` not escaped by an odd run of backslashes."""
    found = []
    for m in re.finditer(re.escape(ch), text):
        run = len(text[: m.start()]) - len(text[: m.start()].rstrip("\\"))
        if run % 2 == 0:
            found.append(m.start())
    return found


def _outside_code(text: str) -> str:
    """`text` without its inline code spans (whose text markdown shows as it is)."""
    return re.sub(r"(`+)(?!`).*?(?<!`)\1(?!`)", "", text)


def test_visible_shows_every_control_as_an_escape() -> None:
    shown = visible(HOSTILE)
    assert not CONTROLS.search(shown) and "\n" not in shown
    assert "\\x1b]0;pwned\\x07\\x1b[2J\\nb\\u202e<img" in shown
    assert visible("caf\udce9") == "caf\\xe9"  # an undecodable byte of a file name


def test_md_text_leaves_nothing_markdown_or_html_acts_on() -> None:
    text = md_text(HOSTILE)
    assert not CONTROLS.search(text) and "\n" not in text
    for ch in "<>|[]`*":
        assert not _unescaped(text, ch), ch
    assert not _unescaped(text, "_f_")  # `_` at a word's edge is escaped
    assert md_text("ego_odometry") == "ego_odometry"  # inside a word it is left as it is
    for start in ("# x", "- x", "+ x", "> x", "1. x", "2) x", "-", "==", "    code"):
        assert not re.match(r"(#|-|\+|=|>|\d+[.)]| {4})", md_text(start)), start
    assert md_text("0.754 s, -1") == "0.754 s, -1"  # no marker: left as it is


def test_md_code_and_link_survive_any_text() -> None:
    code = md_code("a``b`")
    fence = re.match(r"`+", code)
    assert fence is not None and "``" in code and code.startswith("```") and code.endswith("```")
    target = md_link_target("x y/<a>|b](c)\n.md")
    assert target.startswith("<") and target.endswith(">")
    assert not re.search(r"[\s<>()\[\]|]", target[1:-1])
    assert unquote(target[1:-1]) == "x y/<a>|b](c)\n.md"


@pytest.fixture
def hostile_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[Path, str, int]:
    """Two logs named with HOSTILE: the sample bag (audited, with the junctions role remapped
    to a hostile topic it lacks) and a bag whose every topic is hostile (it cannot be
    audited: the error line lists the log's topics)."""
    logs = tmp_path / "logs"
    logs.mkdir()
    good = logs / f"good{HOSTILE}.bag"
    shutil.copy(SAMPLE, good)
    topics = {role: f"{name}{HOSTILE}" for role, name in DEFAULT_TOPICS.items()}
    bad = write_bag(logs / f"bad{HOSTILE}.bag", BagSpec(frames=5, topics=topics))
    out = tmp_path / "out"
    junctions = f"--topic={Role.JUNCTIONS.value}=/map/junctions{HOSTILE}"
    code = main([str(good), str(bad), "--out", str(out), junctions])
    return out, capsys.readouterr().err, code


def test_terminal_lines_hold_no_control_character(hostile_run: tuple[Path, str, int]) -> None:
    _out, err, code = hostile_run
    assert code == 2
    assert not CONTROLS.search(err), err
    errors = [line for line in err.splitlines() if line.startswith("audit: error:")]
    assert len(errors) == 1, err
    assert "\\x1b]0;pwned\\x07" in errors[0]  # the bad log's topic names, shown escaped
    assert "/carla/ego_vehicle/odometry" in errors[0] and "Traceback" not in err
    # every line of the run (progress, the log lines, the run's line) is one of ours
    prefixes = ("[", "audit: error:", str(_out.parent), "2 logs:")
    assert all(line.startswith(prefixes) for line in err.splitlines()), err


def test_report_md_escapes_the_names(hostile_run: tuple[Path, str, int]) -> None:
    out, _err, _code = hostile_run
    run = json.loads((out / "run-summary.json").read_text(encoding="utf-8"))
    folder = Path(run["bags"][0]["output"])
    assert folder.parent == out and HOSTILE in folder.name
    text = (folder / "report.md").read_text(encoding="utf-8")
    assert not CONTROLS.search(text)
    lines = text.split("\n")
    assert lines[0].startswith("# Audit report: good") and lines[1] == ""
    prose = _outside_code(text)
    assert not _unescaped(prose, "<"), "raw HTML: no tag opens without a <"
    # the only links are the report's own: findings.csv and the pictures
    links = re.findall(r"(?<!\\)\[[^\]]*\]\(([^)]*)\)", prose)
    assert links and all(link == "findings.csv" or link.startswith("img/") for link in links)
    assert len(_unescaped(prose, "[")) == len(links)
    rows = [ln for ln in lines if ln.startswith("| junctions |")]
    assert len(rows) == 1 and len(_unescaped(rows[0], "|")) == 7  # six cells, none split
    missing = [ln for ln in lines if ln.startswith("Missing evidence")]
    assert len(missing) == 1 and "pwned" in missing[0]


def test_index_md_escapes_the_names_and_links_every_report(
    hostile_run: tuple[Path, str, int],
) -> None:
    out, _err, _code = hostile_run
    text = (out / "index.md").read_text(encoding="utf-8")
    assert not CONTROLS.search(text)
    targets = re.findall(r"\[report\.md\]\(<([^>]*)>\)", text)
    assert len(targets) == 1
    assert (out / unquote(targets[0])).is_file()
    outside = text.replace(f"<{targets[0]}>", "")
    assert not _unescaped(outside, "<") and not _unescaped(outside, ">"), "raw HTML"
    rows = [ln for ln in text.split("\n") if ln.startswith("| ") and ("good" in ln or "bad" in ln)]
    assert len(rows) == 2
    header = next(ln for ln in text.split("\n") if ln.startswith("| log"))
    cells = len(_unescaped(header, "|"))
    assert all(len(_unescaped(row, "|")) == cells for row in rows)  # as many cells, none split


def test_the_terminal_and_the_reports_show_a_name_alike() -> None:
    from audit.cli.terminal import for_terminal

    name = HOSTILE + "\udce9\U000e0001\u2028\x7f\x9b"
    assert for_terminal(name) == visible(name)
