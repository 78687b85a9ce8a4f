"""Declared lengths and message sizes against the bytes present (issue 13, item 3): a type is
priced from its definition before rosbags generates a decoder for it (which unrolls fixed
arrays of strings and messages into one line of code per element), and every message is
weighed before it is decoded (audit/ingest/budget.py).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from bagfactory import BagSpec, RawTopic, write_bag
from hostile import OBJECTS, assert_partial, good_log, run_cli

from audit.ingest import budget
from audit.ingest.container import TopicError
from audit.ingest.formats import open_container
from audit.ingest.typestore import make_typestore

LIGHT = "audit_msgs/msg/TrafficLightClaim"
OBJECTS_TYPE = "derived_object_msgs/msg/ObjectArray"


def test_a_type_is_priced_from_its_definition_without_unrolling() -> None:
    from rosbags.typesys import get_types_from_msg

    store = make_typestore(ros1=True)
    store.register(get_types_from_msg("string[3] a\nstd_msgs/Header[2] h\nuint8[] b", "x/msg/T"))
    # Header: seq u32, stamp (two u32), frame_id (its u32 length): 16 bytes at least
    assert budget.layout(store.fielddefs, "std_msgs/msg/Header") == budget.Layout(16, 0)
    assert budget.layout(store.fielddefs, "x/msg/T") == budget.Layout(3 * 4 + 2 * 16 + 4, 5)
    store.register(get_types_from_msg("string[2147483647] junk", "x/msg/Huge"))
    shape, why = budget.refusal(store.fielddefs, "x/msg/Huge")
    assert shape.unrolled == 2147483647 and "fixed-array elements" in why


def test_hostile_declared_lengths_cost_their_topics_not_the_log(tmp_path: Path) -> None:
    hostile = (
        # two billion strings: rosbags would generate two billion lines of decoder
        RawTopic("/labels/traffic_light", LIGHT, ("string[2147483647] junk",), (b"\0" * 16,) * 10),
        # two billion bytes declared, 16 present (and 8 connections of it)
        RawTopic(
            "/perception/traffic_light", LIGHT, ("uint8[2147483647] blob",) * 8, (b"\0" * 16,)
        ),
        # 8 strings need 32 bytes at least; each message has 4
        RawTopic("/labels/objects", OBJECTS_TYPE, ("string[8] s",), (b"\0" * 4,) * 10),
    )
    bad = write_bag(
        tmp_path / "declared.bag", BagSpec(frames=30, objects=OBJECTS, raw_topics=hostile)
    )
    good = good_log(tmp_path)
    run = run_cli([str(bad), str(good)], tmp_path / "out")
    assert_partial(
        run,
        bad,
        good,
        "/labels/traffic_light': type audit_msgs/msg/TrafficLightClaim "
        "declares 2147483647 fixed-array elements of strings or messages (limit 512)",
    )
    assert_partial(
        run,
        bad,
        good,
        "declares at least 2147483647 bytes a message, over the message limit of 64 MiB",
    )
    assert_partial(run, bad, good, "declares at least 32 bytes a message, a message has 4")
    assert run.peak_rss_mb < 1000 and run.seconds < 30


def _blob_log(tmp_path: Path, sizes: tuple[int, ...]) -> Path:
    blobs = RawTopic("/blob", "x/msg/Blob", ("uint8[] data",), tuple(b"\0" * n for n in sizes))
    return write_bag(tmp_path / "blob.bag", BagSpec(frames=5, raw_topics=(blobs,)))


def test_a_message_over_the_message_limit_is_skipped_with_a_note(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(budget, "MAX_MESSAGE_BYTES", 100)
    container = open_container(_blob_log(tmp_path, (10, 1000, 20)))
    try:
        sizes = [len(raw) for *_, raw in container.messages("/blob")]
    finally:
        container.close()
    assert sizes == [10, 20]
    assert any(
        "/blob': 1 messages over 0 MiB (the message limit) skipped" in n for n in container.notes
    ), container.notes


def test_a_topic_is_cut_at_the_topic_limit_with_a_note(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(budget, "MAX_TOPIC_BYTES", 25)
    container = open_container(_blob_log(tmp_path, (10, 10, 10, 10)))
    try:
        sizes = [len(raw) for *_, raw in container.messages("/blob")]
    finally:
        container.close()
    assert sizes == [10, 10]
    assert any("/blob': cut after" in n and "the topic limit" in n for n in container.notes)


def test_a_message_shorter_than_its_type_costs_the_topic(tmp_path: Path) -> None:
    short = RawTopic("/short", "x/msg/Fixed", ("float64[4] v",), (b"\0" * 32, b"\0" * 8))
    container = open_container(write_bag(tmp_path / "short.bag", BagSpec(raw_topics=(short,))))
    try:
        with pytest.raises(TopicError, match="at least 32 bytes a message, a message has 8"):
            list(container.messages("/short"))
    finally:
        container.close()


def test_connections_share_a_definition_and_are_priced_together(tmp_path: Path) -> None:
    same = RawTopic("/same", "x/msg/S", ("string[100] s",) * 8, (b"\0" * 400,) * 3)
    # one comment apart: eight definitions, eight decoders rosbags would generate
    apart = tuple(f"string[100] s  # {k}" for k in range(8))
    distinct = RawTopic("/apart", "x/msg/S", apart, (b"\0" * 400,))
    log = write_bag(tmp_path / "conns.bag", BagSpec(raw_topics=(same, distinct)))
    container = open_container(log)
    try:
        decoded = [decode(raw) for _, _, decode, raw in container.messages("/same")]
        assert len(decoded) == 24 and decoded[0].s == [""] * 100
        stores = {id(container.typestore(c)) for c in container.connections() if c.topic == "/same"}
        assert len(stores) == 1
        with pytest.raises(TopicError, match="definitions of the topic declare"):
            list(container.messages("/apart"))
    finally:
        container.close()
