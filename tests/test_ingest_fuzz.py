"""Arbitrary bytes as a log never raise anything but IngestError."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from audit.errors import IngestError
from audit.ingest import read_log
from audit.ingest.formats import register_format
from audit.ingest.tables import DEFAULT_TOPICS

PREFIXES = [b"", b"#ROSBAG V2.0\n", b"\x89MCAP0\r\n", b"SQLite format 3\x00"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    prefix=st.sampled_from(PREFIXES),
    body=st.binary(max_size=600),
    suffix=st.sampled_from([".bag", ".mcap", ".db3", ".txt"]),
)
def test_arbitrary_bytes_raise_only_ingest_error(prefix: bytes, body: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"fuzz{suffix}"
        path.write_bytes(prefix + body)
        with pytest.raises(IngestError):
            read_log(path, DEFAULT_TOPICS)


def test_missing_path_is_ingest_error(tmp_path: Path) -> None:
    with pytest.raises(IngestError, match="no such file"):
        read_log(tmp_path / "nope.bag", DEFAULT_TOPICS)


def test_duplicate_format_is_rejected() -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_format("ros1", lambda p: False)(lambda p: None)  # type: ignore[arg-type,return-value]
