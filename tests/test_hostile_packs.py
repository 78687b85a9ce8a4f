"""Hostile rule packs as a user runs them (issue 13, item 1 and acceptance): through the CLI
under the 2 GB address-space limit, each is one error line naming the pack's file, exit 2,
the run summary written, no traceback, and nothing the pack's text asked for happened."""

from __future__ import annotations

from pathlib import Path

import pytest
from hostile import assert_clean, good_log, run_cli

from datalog.registry import PACK_DIR


def _pack(folder: Path, dl_extra: str = "", toml_edit: tuple[str, str] = ("", "")) -> Path:
    folder.mkdir()
    toml = (PACK_DIR / "traffic_light.toml").read_text(encoding="utf-8")
    toml = toml.replace("[pack]\n", '[pack]\nevidence = "traffic_light"\n', 1)
    assert toml_edit[0] in toml
    toml = toml.replace(*toml_edit, 1)
    dl = (PACK_DIR / "traffic_light.dl").read_text(encoding="utf-8") + dl_extra
    (folder / "traffic_light.toml").write_text(toml, encoding="utf-8")
    (folder / "traffic_light.dl").write_text(dl, encoding="utf-8")
    return folder / "traffic_light.dl"


def _code_running(tmp_path: Path) -> tuple[Path, str]:
    """The issue's attack: lines appended to a copy of traffic_light.dl whose string constant
    spans a `#` line, which Python (the old loader) ran as code."""
    marker = tmp_path / "pwned"
    extra = (
        "ab_green(F) <= cross_moving(F, V, S) & claim_light(F, V, '''\n"
        f"# ''') ; __import__('os').system('id > {marker}') ; _x = ('''\n"
        "  ''')\n"
    )
    return _pack(tmp_path / "pack", dl_extra=extra), "a comment line inside a rule"


def _wide_template(tmp_path: Path) -> tuple[Path, str]:
    """A format width in an explanation: 50 MB of spaces per finding under str.format."""
    edit = ('explanation = "Claimed {claimed}', 'explanation = "Claimed {claimed:>50000000}')
    return _pack(tmp_path / "pack", toml_edit=edit), "{claimed:>50000000}"


def _deep(tmp_path: Path) -> tuple[Path, str]:
    """A rule 100,000 conjuncts deep: Python's parser raises RecursionError."""
    extra = "ab_green(F) <= " + " & ".join(["governed(F, L, G)"] * 100_000) + "\n"
    return _pack(tmp_path / "pack", dl_extra=extra), "nested too deeply to parse"


@pytest.mark.parametrize("make", [_code_running, _wide_template, _deep], ids=lambda f: f.__name__)
def test_a_hostile_pack_is_one_line_and_runs_nothing(tmp_path: Path, make: object) -> None:
    pack, expected = make(tmp_path)  # type: ignore[operator]
    good = good_log(tmp_path)
    run = run_cli([str(good), "--rules", str(pack)], tmp_path / "out")
    assert_clean(run)  # no traceback, the summary written, within 60 s
    assert run.code == 2, run.stderr
    (line,) = run.error_lines()
    assert "traffic_light" in line and expected in line, line
    assert "\n" not in line and len(line) < 600
    assert run.summary["exit_code"] == 2
    assert not (tmp_path / "pwned").exists()  # no code of the pack ran
    assert sum(p.stat().st_size for p in (tmp_path / "out").rglob("*") if p.is_file()) < 1 << 20
    assert run.peak_rss_mb < 1000
