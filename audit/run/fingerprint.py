"""Incremental runs: when a log's finished result still stands, and the record that says so.

A log is skipped when two fingerprints match the record its last good audit left in its
folder (`<out>/<log>/fingerprint.json`):

- its content fingerprint: per file (the log, or every file of a rosbag2 folder) the size,
  the modification time and the sha256 of its first 64 KiB and last 1 MiB, where a ROS1
  bag keeps its header and index and an MCAP file its summary and footer; with `--verify`
  the size and the sha256 of every byte instead (what a rewrite that keeps the size and the
  time needs);
- the audit fingerprint: the sha256 of the package version and its code, the resolved
  config (all but `workers`, which changes how, not what, is computed), the text of every
  rule pack that runs, and every file of the perception weights when the model runs.

The record is written after the folder is swapped into place; the swap replaces the old
folder whole, so a run killed in between leaves a folder without a record, audited again
next time, never a record that vouches for other reports.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import stat
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from audit import __version__
from audit.atomic import write_text_atomic
from audit.config import AuditConfig

RECORD_FILE = "fingerprint.json"
HEAD_BYTES = 64 * 1024
TAIL_BYTES = 1024 * 1024
_CHUNK = 1024 * 1024


@dataclass(frozen=True)
class Incremental:
    """How `audit_and_write` treats a log whose result still stands: `audit` is the audit
    fingerprint of the run, `run_id` the run that writes new records; `force` audits every
    log again, `verify` compares whole-file hashes."""

    audit: str
    run_id: str
    force: bool = False
    verify: bool = False


def _files(path: Path) -> Iterator[tuple[str, Path]]:
    if path.is_dir():
        for root, dirs, files in os.walk(path):
            dirs.sort()
            for name in sorted(files):
                full = Path(root) / name
                yield full.relative_to(path).as_posix(), full
    else:
        yield path.name, path


def content_fingerprint(path: Path, verify: bool = False) -> dict[str, Any]:
    """The log's content fingerprint (OSError where it cannot be read: the audit says why)."""
    parts = []
    for rel, file in _files(path):
        st = file.stat()
        if not stat.S_ISREG(st.st_mode):  # a FIFO would block the read, a device never end it
            raise OSError(f"{file}: not a regular file")  # the audit refuses it in its own line
        digest = hashlib.sha256()
        with open(file, "rb") as fh:
            if verify or st.st_size <= HEAD_BYTES + TAIL_BYTES:
                while chunk := fh.read(_CHUNK):
                    digest.update(chunk)
            else:
                digest.update(fh.read(HEAD_BYTES))
                fh.seek(st.st_size - TAIL_BYTES)
                digest.update(fh.read(TAIL_BYTES))
        part: dict[str, Any] = {"file": rel, "size": st.st_size, "sha256": digest.hexdigest()}
        if not verify:
            part["mtime_ns"] = st.st_mtime_ns
        parts.append(part)
    return {"kind": "full" if verify else "quick", "files": parts}


def audit_fingerprint(cfg: AuditConfig) -> str:
    """What the audit of any log depends on besides the log, as one sha256."""
    from audit.run.pipeline import rule_packs  # as the audit loads them (ConfigError)

    config = dataclasses.asdict(dataclasses.replace(cfg, workers=1))
    packs = {
        pack.name: {s: _sha256(Path(pack.path).with_suffix(s)) for s in (".dl", ".toml")}
        for pack in rule_packs(cfg)
    }
    models: dict[str, str] = {}
    if cfg.perception.enabled:
        weights = Path(cfg.perception.weights_dir) if cfg.perception.weights_dir else _shipped()
        models = {rel: _sha256(p) for rel, p in _files(weights)} if weights.is_dir() else {}
    what = {
        "version": __version__,
        "code": _code_sha256(),
        "config": config,
        "rule_packs": packs,
        "models": models,
    }
    text = json.dumps(what, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _shipped() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("perception")  # not imported: that would load torch
    roots = list(spec.submodule_search_locations or []) if spec else []
    return Path(roots[0]) / "weights" if roots else Path("perception/weights")


def _code_sha256() -> str:
    """The project's own code: a change to it without a new version still re-audits."""
    digest = hashlib.sha256()
    here = Path(__file__).resolve().parents[2]
    for package in ("audit", "datalog", "reports", "perception"):
        for rel, p in _files(here / package):
            if rel.endswith(".py") and "__pycache__" not in rel:
                digest.update(f"{package}/{rel}\0".encode())
                digest.update(p.read_bytes())
    return digest.hexdigest()


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            while chunk := fh.read(_CHUNK):
                digest.update(chunk)
    except OSError:
        return "absent"
    return digest.hexdigest()


def read_record(folder: Path) -> dict[str, Any] | None:
    """The record of the folder's last good audit; None where there is none or it is not
    one this code wrote (anything unreadable means: audit again)."""
    try:
        data = json.loads((folder / RECORD_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("entry"), dict):
        return None
    return data


def still_stands(record: Mapping[str, Any] | None, content: Mapping[str, Any], audit: str) -> bool:
    """Whether the recorded result is the one an audit now would give."""
    if record is None or record.get("audit") != audit:
        return False
    key = "content_full" if content["kind"] == "full" else "content"
    return record.get(key) == content


def write_record(
    folder: Path,
    content: Mapping[str, Any],
    inc: Incremental,
    entry: Mapping[str, Any],
    full: Mapping[str, Any] | None = None,
) -> None:
    """`fingerprint.json` beside the reports just swapped into place."""
    record = {
        "audit": inc.audit,
        "content": content,
        "run_id": inc.run_id,
        "entry": dict(entry),
    }
    if full is not None:
        record["content_full"] = full
    write_text_atomic(folder / RECORD_FILE, json.dumps(record, indent=2, sort_keys=True) + "\n")
