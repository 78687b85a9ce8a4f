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


_BASES: dict[str, bytes] = {}


def _base(form: str) -> tuple[bytes, str]:
    """A small real log of `form` (bytes, suffix), written once per test session: ego,
    road users, a light with its claims and status, and a camera."""
    suffix = {"ros1": ".bag", "mcap": ".mcap", "db3": ".db3"}[form]
    if form not in _BASES:
        from bagfactory import BagSpec, LightSpec, ObjectSpec, write_bag

        objects = tuple(
            ObjectSpec(track_id=100 + k, x0_m=10.0 * k, y0_m=3.5 * (k % 2), vx_mps=6.0)
            for k in range(6)
        )
        with tempfile.TemporaryDirectory() as tmp:
            spec = BagSpec(
                frames=40,
                objects=objects,
                lights=(LightSpec(light_id=1, x_m=40.0, y_m=0.0),),
                light_claims={"/labels/traffic_light": [(True, 1, 2)] * 40},
                status={0: {1: 2}},
                camera="bgr8",
                image_size=(64, 48),
            )
            _BASES[form] = write_bag(Path(tmp) / "base", spec, form).read_bytes()
    return _BASES[form], suffix


def _damaged(form: str, keep: float, damage: list[tuple[float, bytes]], where: Path) -> Path:
    """The base log of `form` cut after `keep` of its bytes and overwritten with each
    (position as a share, junk) of `damage`, written in `where`."""
    data, suffix = _base(form)
    buf = bytearray(data[: max(1, int(len(data) * keep))])
    for at_share, junk in damage:
        at = int(at_share * max(0, len(buf) - len(junk)))
        buf[at : at + len(junk)] = junk
    path = where / f"damaged{suffix}"
    path.write_bytes(bytes(buf))
    return path


@settings(max_examples=90, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    form=st.sampled_from(["ros1", "mcap", "db3"]),
    keep=st.floats(0.05, 1.0),
    damage=st.lists(st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=48)), max_size=4),
)
def test_a_damaged_real_log_reads_or_raises_ingest_error(
    form: str, keep: float, damage: list[tuple[float, bytes]]
) -> None:
    """A real log cut anywhere and overwritten in places (the recovery's own parsers walk
    such bytes): its tables, or one IngestError, never another exception."""
    with tempfile.TemporaryDirectory() as tmp:
        path = _damaged(form, keep, damage, Path(tmp))
        try:
            tables = read_log(path, DEFAULT_TOPICS)
        except IngestError as err:
            assert "\n" not in str(err)
        else:
            assert tables.n_frames >= 0


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    form=st.sampled_from(["ros1", "mcap", "db3"]),
    keep=st.floats(0.1, 1.0),
    damage=st.lists(st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=48)), max_size=3),
    perception=st.booleans(),
)
def test_a_damaged_log_through_the_whole_audit_ends_in_a_documented_exit_code(
    form: str, keep: float, damage: list[tuple[float, bytes]], perception: bool
) -> None:
    """The whole audit, not only the reader: 0, 1 or 2, never a traceback (fuzzing this way
    found a clustering crash on NaN poses and a look-ahead crash on very short logs)."""
    import contextlib
    import io

    from audit.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        path = _damaged(form, keep, damage, Path(tmp))
        args = [str(path), "--out", str(Path(tmp) / "out"), "--quiet"]
        if perception:
            args += ["--perception", "--invoke", "uncertainty", "--uncertainty", "temporal"]
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(args)
        assert rc in (0, 1, 2)
        assert "Traceback" not in err.getvalue()
