"""Declared lengths and message sizes against the bytes present (issue 13, item 3): a type is
priced from its definition before rosbags generates a decoder for it (which unrolls fixed
arrays of strings and messages into one line of code per element), and every message is
weighed before it is decoded (audit/ingest/budget.py).
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from bagfactory import BagSpec, RawTopic, write_bag
from hostile import OBJECTS, assert_failed_alone, assert_partial, good_log, run_cli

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


# --- [ingest] max_memory_mb: what one log's audit may add to the process's memory -----------


def _grow(mb: int, chunk_mb: int = 8) -> list[bytearray]:
    held = []
    for _ in range(mb // chunk_mb):
        held.append(bytearray(chunk_mb << 20))  # zeroed: the pages are resident
        time.sleep(0.005)
    return held


def test_the_memory_watch_stops_a_log_over_its_budget(tmp_path: Path) -> None:
    watch = budget.MemoryWatch(tmp_path / "big.bag", 64)
    t0 = time.perf_counter()
    with pytest.raises(budget.OverBudget), watch:
        _grow(4000)  # 4 GB if nothing stopped it
    assert watch.fired and 64 <= watch.peak_mb < 1000
    assert time.perf_counter() - t0 < 10
    assert "big.bag: the log's audit took more than 64 MB" in watch.error()
    assert "[ingest] max_memory_mb" in watch.error()
    time.sleep(0.2)  # nothing lands after the `with`


def test_a_firing_swallowed_inside_the_log_still_fails_it(tmp_path: Path) -> None:
    # ingest turns a broken topic's exception into a warning; the watch's is no Exception,
    # and leaving the `with` raises it again however the log's code dealt with it
    watch = budget.MemoryWatch(tmp_path / "big.bag", 32)
    swallowed = []
    with pytest.raises(budget.OverBudget), watch:
        try:
            _grow(4000)
        except BaseException as err:  # what no code of the project does: still not enough
            swallowed.append(type(err).__name__)
    assert swallowed == ["OverBudget"]


def test_within_its_budget_or_unlimited_a_log_is_not_stopped(tmp_path: Path) -> None:
    for limit, grown in ((512, 64), (0, 128)):
        watch = budget.MemoryWatch(tmp_path / "ok.bag", limit)
        with watch:
            held = _grow(grown)
            time.sleep(0.2)
        del held
        assert not watch.fired
    time.sleep(0.2)


def test_a_stop_of_the_run_wins_over_the_budget(tmp_path: Path) -> None:
    watch = budget.MemoryWatch(tmp_path / "big.bag", 16)
    with pytest.raises(KeyboardInterrupt), watch:
        try:
            _grow(4000)
        except budget.OverBudget:
            raise KeyboardInterrupt from None  # Ctrl-C while the log unwound


# Inside the CLI: the log named "hungry" takes 40 MB more every 10 ms as its ingest starts
# (20 GB if nothing stopped it), injected into the CLI and every --jobs worker by a
# sitecustomize on PYTHONPATH
_HUNGRY = """
import time
import audit.run.pipeline as pipeline

_read_log = pipeline.read_log


def _hungry(path, *args, **kwargs):
    if path.stem == "hungry":
        held = []
        for _ in range(500):
            held.append(bytearray(40 << 20))
            time.sleep(0.01)
    return _read_log(path, *args, **kwargs)


pipeline.read_log = _hungry
"""


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_log_over_its_memory_budget_fails_alone(tmp_path: Path, jobs: int) -> None:
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_HUNGRY, encoding="utf-8")
    config = tmp_path / "budget.toml"
    config.write_text("[ingest]\nmax_memory_mb = 300\n")
    bad = write_bag(tmp_path / "hungry.bag", BagSpec(frames=30, objects=OBJECTS))
    good = good_log(tmp_path)
    args = [str(bad), str(good), "--config", str(config), "--jobs", str(jobs)]
    run = run_cli(args, tmp_path / "out", hook=hook)  # under the 2 GB address-space limit
    entry = assert_failed_alone(run, bad, good, "MemoryBudgetError")
    (line,) = run.error_lines()
    assert "took more than 300 MB of memory ([ingest] max_memory_mb)" in line, line
    assert "traceback" not in entry and not (tmp_path / "out" / "hungry").exists()
    assert run.peak_rss_mb < 1500 and run.seconds < 60


def test_a_message_over_the_real_message_limit_costs_only_itself(tmp_path: Path) -> None:
    # through the CLI and without patching the limit: one 65 MiB message among small ones, on
    # a topic the audit reads (the objects role), under the 2 GB address-space limit
    sizes = (16, budget.MAX_MESSAGE_BYTES + (1 << 20), 16)  # 65 MiB
    blobs = RawTopic(
        "/labels/objects", OBJECTS_TYPE, ("uint8[] data",), tuple(b"\0" * n for n in sizes)
    )
    bad = write_bag(
        tmp_path / "big_message.bag", BagSpec(frames=30, objects=OBJECTS, raw_topics=(blobs,))
    )
    good = good_log(tmp_path)
    run = run_cli([str(bad), str(good)], tmp_path / "out")
    assert_partial(run, bad, good, "1 messages over 64 MiB (the message limit) skipped")
    assert run.peak_rss_mb < 1000
