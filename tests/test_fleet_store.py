"""The findings store across nights, and `audit diff` (issue 14, items 4 and 5)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pandas as pd
import pytest
from fleet_logs import FIRST_ERROR, SECOND_ERROR, fix_labels

import audit.findings
from audit.cli import main
from audit.errors import ConfigError
from audit.store import append_run, run_ids, store_dir

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def nights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three nights over one log `drive.bag`: night 1 has the first label error only (the
    second fixed), night 2 the second only (the first fixed, the second back), night 3 is
    night 2 again, unchanged."""
    tmp = tmp_path_factory.mktemp("nights")
    logs, out = tmp / "logs", tmp / "out"
    logs.mkdir()
    fix_labels(logs / "drive.bag", SECOND_ERROR)
    assert main([str(logs), "--out", str(out), "--quiet"]) == 1
    fix_labels(logs / "drive.bag", FIRST_ERROR)
    assert main([str(logs), "--out", str(out), "--quiet"]) == 1
    assert main([str(logs), "--out", str(out), "--quiet"]) == 1
    return out


def test_every_run_is_in_the_store_and_load_reads_one_or_all(nights: Path) -> None:
    ids = run_ids(nights)
    assert len(ids) == 3 and ids == sorted(ids)
    latest = audit.findings.load(nights)
    assert set(latest["run_id"]) == {ids[-1]} and list(latest["first_frame"]) == [246]
    first = audit.findings.load(nights, run=ids[0])
    assert list(first["first_frame"]) == [92] and first["severity"].dtype.ordered
    assert isinstance(first["evidence"][0], dict) and isinstance(first["chain"][0], tuple)
    assert len(audit.findings.load(nights, run="all")) == 3
    assert list(audit.findings.load(nights, run="latest~1")["run_id"]) == [ids[1]]
    with pytest.raises(ConfigError, match="no run 'nope'"):
        audit.findings.load(nights, run="nope")
    # the same rows as the log's findings.csv, and every findings row has its run
    on_disk = audit.findings.load(nights / "drive.bag")
    cols = [c for c in on_disk.columns if c not in ("chain", "evidence", "severity")]
    pd.testing.assert_frame_equal(latest[cols].reset_index(drop=True), on_disk[cols])
    run = json.loads((nights / "run-summary.json").read_text())
    assert run["run_id"] == ids[-1] and run["statistics"]["skipped"] == 1


def test_index_md_lists_the_runs_with_dates_and_counts(nights: Path) -> None:
    text = (nights / "index.md").read_text()
    assert "## Runs in the findings store" in text
    rows = [line for line in text.splitlines() if line.startswith("| 2026") or "Z-" in line[:40]]
    listed = [line.split(" | ")[0].lstrip("| ") for line in rows if line.startswith("| ")]
    assert listed[:3] == run_ids(nights)[::-1]


def test_diff_finds_one_resolved_and_one_new(
    nights: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ids = run_ids(nights)
    capsys.readouterr()
    assert main(["diff", ids[0], ids[1], "--out", str(nights)]) == 1  # a new error-level finding
    out = capsys.readouterr().out
    assert "1 new (1 at or above warning), 1 resolved, 0 unchanged." in out
    table = pd.read_csv(nights / "diffs" / f"{ids[0]}..{ids[1]}.csv")
    by = {r["status"]: r for r in table.to_dict("records")}
    assert sorted(table["status"]) == ["new", "resolved"]
    assert by["resolved"]["first_frame"] == 92 and by["new"]["first_frame"] == 246
    # the default: the last two runs, the same log unchanged: nothing new, exit 0
    assert main(["diff", "--out", str(nights), "--quiet"]) == 0
    assert "0 new (0 at or above warning), 0 resolved, 1 unchanged." in capsys.readouterr().out
    assert main(["diff", "nope", "--out", str(nights)]) == 2


def test_the_docs_query_is_the_same_in_pandas_and_duckdb(nights: Path) -> None:
    pytest.importorskip("duckdb")
    text = (ROOT / "docs" / "findings.md").read_text()
    section = text[text.index("## The findings store") :]
    blocks = section.split("```python\n")[1:3]
    env: dict[str, object] = {"OUT": str(nights)}
    for block in blocks:
        exec(block.split("```")[0], env)  # the docs' own snippets
    counts, same = env["counts"], env["same"]
    assert isinstance(counts, pd.Series) and isinstance(same, pd.DataFrame)
    assert dict(counts) == dict(zip(same["rule_id"], same["n"])) and len(counts) == 1


def test_a_killed_writer_leaves_the_store_as_it_was(nights: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    shutil.copytree(nights, out)
    before = run_ids(out)
    # what a writer killed before its rename leaves: a temporary beside the store
    dead = out / f".store.tmp-{'0' * 32}"
    (dead / "findings.parquet").parent.mkdir()
    (dead / "findings.parquet").write_bytes(b"PAR1 half a file")
    assert run_ids(out) == before and len(audit.findings.load(out, run="all")) == 3
    summary = json.loads((out / "run-summary.json").read_text())
    summary["run_id"] = "20991231T000000000Z-abcdef"
    append_run(out, summary)  # the next writer removes the dead one's temporary
    assert not dead.exists() and run_ids(out) == [*before, summary["run_id"]]
    assert sorted(os.listdir(store_dir(out))) == [f"run={r}" for r in run_ids(out)]
