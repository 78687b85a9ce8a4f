"""Docs that cannot drift: README help text, install/test commands, documented config keys."""

from __future__ import annotations

import dataclasses
import re
import sys
import tomllib
from pathlib import Path

import pytest

from audit.cli import build_parser
from audit.config import AuditConfig, config_from_mapping

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def help_text() -> str:
    """`audit --help` as the README shows it (100 columns)."""
    import os

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"
    try:
        return build_parser().format_help().rstrip()
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


def test_readme_shows_the_current_help() -> None:
    assert help_text() in README, "README's `audit --help` block is stale: run this file"


def test_ci_runs_the_readme_commands() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    blocks = re.findall(r"```sh\n(.*?)\n```", README, flags=re.S)
    setup, test = blocks[0], blocks[1]
    install = setup.split("&&")[2].strip()
    assert install in ci
    assert test.strip() in ci


def test_quick_start_shows_a_finding(tmp_path: Path) -> None:
    # the README's one line: install, audit the sample bag, then show the report; that last
    # part once was `head -n 40`, which stopped two lines before the first incident
    import shlex
    import subprocess

    from audit.cli import main

    setup = re.findall(r"```sh\n(.*?)\n```", README, flags=re.S)[0]
    audit_cmd, show = setup.split("&&")[-1].split(";", 1)
    args = shlex.split(audit_cmd)
    assert args[0] == "audit" and "--out" not in args  # so the output is audit-out/
    logs = [str(ROOT / a) if a.startswith("sample_bags/") else a for a in args[1:]]
    assert main([*logs, "--out", str(tmp_path / "audit-out"), "--quiet"]) == 1
    shown = subprocess.run(
        ["bash", "-c", show], cwd=tmp_path, capture_output=True, text=True, check=True
    ).stdout
    assert "### 0. `traffic_light.red_contradicted`" in shown
    assert "> Claimed red for light 8 from frame 92 to 111 (9.2 s to 11.1 s into the log)" in shown
    assert "![bird's-eye view of finding 0]" in shown


@pytest.mark.parametrize(
    "doc", ["README.md", *sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))]
)
def test_docs_point_only_at_files_in_the_repository(doc: str) -> None:
    # docs/ARCHITECTURE.md once began "Read `../shared/STYLE.md`", a file no clone has
    path = ROOT / doc
    text = path.read_text(encoding="utf-8")
    links = [t for t in re.findall(r"\]\(([^)\s]+)\)", text) if not re.match(r"[a-z]+:|#", t)]
    outside = re.findall(r"`(\.\./[^`\s]*)`", text)  # a path written as code, not linked
    for target in [*links, *outside]:
        resolved = (path.parent / target.split("#")[0]).resolve()
        assert ROOT in resolved.parents, f"{doc} points outside the repository: {target}"
        assert resolved.exists(), f"{doc} points at a missing file: {target}"


def test_config_doc_parses_and_covers_every_key() -> None:
    doc = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    block = re.search(r"```toml\n(.*?)\n```", doc, flags=re.S)
    assert block
    data = tomllib.loads(block.group(1))
    cfg = config_from_mapping(data, where="docs/config.md")
    defaults = AuditConfig()
    for section in ("align", "ingest", "signals", "clusters", "invoke", "perception", "report"):
        documented = set(data[section])
        known = {f.name for f in dataclasses.fields(getattr(defaults, section))}
        assert documented == known, f"[{section}] documented {documented ^ known} differ"
        # the documented values are the defaults
        assert getattr(cfg, section) == getattr(defaults, section), section


@pytest.mark.parametrize("name", ["log-contract.md", "config.md", "findings.md", "simulate.md"])
def test_linked_docs_exist(name: str) -> None:
    assert f"docs/{name}" in README and (ROOT / "docs" / name).is_file()


if __name__ == "__main__":  # regenerate the README help block
    text = re.sub(
        r"(`audit --help`:\n\n```text\n)(.*?)(\n```)",
        lambda m: m.group(1) + help_text() + m.group(3),
        README,
        count=1,
        flags=re.S,
    )
    (ROOT / "README.md").write_text(text, encoding="utf-8")
    sys.exit(0)
