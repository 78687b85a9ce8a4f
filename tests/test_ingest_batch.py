"""The batch decoders give exactly the tables rosbags' per-message deserialisation gives
(issue 17): on every sample bag, every vendored third-party bag, damaged logs of every
format, and messages of mixed, odd and broken layouts fed to the decoders directly."""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from test_ingest_fuzz import _damaged
from test_ingest_realbags import CASES
from testdata import REALBAGS

from audit.errors import IngestError
from audit.ingest import batch, fastobjects
from audit.ingest import decode as dec
from audit.ingest import read as rd
from audit.ingest.tables import DEFAULT_TOPICS, LogTables, Role
from audit.ingest.typestore import make_typestore

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = sorted((ROOT / "sample_bags").glob("*.bag")) + sorted(
    (ROOT / "sample_bags").glob("*.mcap")
)
HOT = (
    Role.EGO_ODOMETRY,
    Role.OBJECTS,
    Role.LABEL_LIGHT,
    Role.TRUTH_OBJECTS,
    Role.CAMERA_COMPRESSED,
)
SMALL_BATCH = 96  # the decoders fed directly work in batches of this many messages


@pytest.fixture
def small_batches(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(batch, "BATCH_MESSAGES", SMALL_BATCH)


def _read(path: Path, topics: dict[Role, str], per_message: bool) -> LogTables | str:
    """The log's tables (or its IngestError line), batch-decoded or every message by rosbags."""
    original = rd._batch_acc
    if per_message:
        rd._batch_acc = lambda *args: None  # type: ignore[assignment]
    try:
        return rd.read_log(path, topics)
    except IngestError as err:
        return f"IngestError: {err}"
    finally:
        rd._batch_acc = original


def _assert_same(got: LogTables | str, want: LogTables | str) -> None:
    if isinstance(got, str) or isinstance(want, str):
        assert got == want
        return
    for f in dataclasses.fields(LogTables):
        a, b = getattr(got, f.name), getattr(want, f.name)
        if f.name == "coverage":  # the same but for how each message was decoded
            a = {k: dataclasses.replace(v, slow_path=0) for k, v in a.items()}
            b = {k: dataclasses.replace(v, slow_path=0) for k, v in b.items()}
        if isinstance(a, pd.DataFrame):
            pd.testing.assert_frame_equal(a, b, check_exact=True, obj=f.name)
        elif isinstance(a, dict) and any(isinstance(v, pd.DataFrame) for v in a.values()):
            assert a.keys() == b.keys(), f.name
            for key in a:
                pd.testing.assert_frame_equal(a[key], b[key], check_exact=True, obj=key)
        elif f.name == "camera" and a is not None and b is not None:
            assert a.payloads == b.payloads and np.array_equal(a.frames, b.frames)
            assert (a.encoding, a.width, a.height) == (b.encoding, b.width, b.height)
            assert np.array_equal(a.stamps_ns, b.stamps_ns)
        else:
            assert a == b, f.name


@pytest.mark.parametrize("path", SAMPLES, ids=[p.name for p in SAMPLES])
def test_every_sample_bag_gives_the_tables_of_rosbags(path: Path) -> None:
    got = _read(path, dict(DEFAULT_TOPICS), per_message=False)
    _assert_same(got, _read(path, dict(DEFAULT_TOPICS), per_message=True))
    assert not isinstance(got, str)
    for role in HOT:  # and the batch decoder did the work: nothing took the slow path
        cov = got.coverage[role]
        if cov.present:
            assert cov.messages > 0 and cov.slow_path == 0, (role, cov)


@pytest.mark.parametrize(("rel", "ego"), [c[:2] for c in CASES], ids=[c[0] for c in CASES])
def test_every_third_party_bag_gives_the_tables_of_rosbags(rel: str, ego: str | None) -> None:
    topics = dict(DEFAULT_TOPICS)
    if ego is not None:
        topics[Role.EGO_ODOMETRY] = ego
    got = _read(REALBAGS / rel, topics, per_message=False)
    _assert_same(got, _read(REALBAGS / rel, topics, per_message=True))


def test_third_party_odometry_is_batch_decoded() -> None:
    """robot_localization's own Odometry definition (a real recorder's) fits the template."""
    rel, ego, _ = CASES[0]
    got = _read(REALBAGS / rel, {**DEFAULT_TOPICS, Role.EGO_ODOMETRY: str(ego)}, False)
    assert not isinstance(got, str)
    assert got.coverage[Role.EGO_ODOMETRY].messages > 3000
    assert got.coverage[Role.EGO_ODOMETRY].slow_path == 0


FORMS = ["ros1", "mcap", "db3"]


@pytest.mark.parametrize("form", FORMS)
def test_damaged_logs_give_the_tables_of_rosbags(form: str, tmp_path: Path) -> None:
    """The fuzz test's real log, cut and overwritten at seeded places (damage inside object
    arrays, odometry and claims included): the same tables, or the same IngestError."""
    _compare_damaged(form, tmp_path, cases=8, seed=17, slow_expected=False)


@pytest.mark.slow
@pytest.mark.parametrize("form", FORMS)
def test_many_damaged_logs_give_the_tables_of_rosbags(form: str, tmp_path: Path) -> None:
    _compare_damaged(form, tmp_path, cases=60, seed=1717, slow_expected=True)


def _compare_damaged(form: str, tmp_path: Path, cases: int, seed: int, slow_expected: bool) -> None:
    rng = random.Random(seed)
    slow = 0
    for case in range(cases):
        keep = rng.uniform(0.3, 1.0)
        damage = [
            (rng.random(), rng.randbytes(rng.randint(1, 24))) for _ in range(rng.randint(1, 4))
        ]
        where = tmp_path / str(case)
        where.mkdir()
        path = _damaged(form, keep, damage, where)
        got = _read(path, dict(DEFAULT_TOPICS), per_message=False)
        _assert_same(got, _read(path, dict(DEFAULT_TOPICS), per_message=True))
        if not isinstance(got, str):
            slow += sum(got.coverage[r].slow_path for r in HOT)
    # over many cases some damage lands in a hot topic and takes the slow path
    assert slow > 0 or not slow_expected


# --- the decoders fed directly ----------------------------------------------------------------


def _header(store: Any, ros1: bool, ns: int, frame_id: str) -> Any:
    t = store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    kw: dict[str, Any] = {"stamp": t, "frame_id": frame_id}
    if ros1:
        kw["seq"] = 0
    return store.types["std_msgs/msg/Header"](**kw)


def _object_array(store: Any, ros1: bool, rng: random.Random, ns: int, uniform: bool) -> Any:
    from bagfactory import build

    frame = "map" if uniform else rng.choice(["map", "", "odom_frame", "ü"])
    objs = []
    for k in range(rng.choice([0, 1, 2, 3, 7]) if not uniform else 5):
        dims = [4.5, 1.8, 1.5] if uniform else [1.0 + k, 2.0, 0.5][: rng.randint(0, 3)]
        shape = build(
            store,
            "shape_msgs/msg/SolidPrimitive",
            type=1 if uniform or rng.random() < 0.7 else 2,
            dimensions=np.asarray(dims[:3], dtype=np.float64),
        )
        pose = build(
            store,
            "geometry_msgs/msg/Pose",
            position=build(store, "geometry_msgs/msg/Point", x=rng.uniform(-50, 50), y=k * 1.5),
            orientation=build(
                store, "geometry_msgs/msg/Quaternion", z=rng.uniform(-1, 1), w=rng.uniform(0, 1)
            ),
        )
        twist = build(
            store,
            "geometry_msgs/msg/Twist",
            linear=build(store, "geometry_msgs/msg/Vector3", x=rng.uniform(0, 9), y=0.25),
        )
        points = [
            build(store, "geometry_msgs/msg/Point32", x=float(i), y=1.0, z=0.0)
            for i in range(0 if uniform else rng.randint(0, 2))
        ]
        objs.append(
            build(
                store,
                fastobjects.OBJECT,
                header=_header(store, ros1, ns, frame if uniform or k else "map"),
                id=100 + k,
                classification=rng.randint(0, 12),
                pose=pose,
                twist=twist,
                shape=shape,
                polygon=build(store, "geometry_msgs/msg/Polygon", points=points),
            )
        )
    return build(store, fastobjects.ARRAY, header=_header(store, ros1, ns, frame), objects=objs)


def _odometry(store: Any, ros1: bool, rng: random.Random, ns: int, uniform: bool) -> Any:
    from bagfactory import build

    child = "ego_vehicle" if uniform else rng.choice(["ego_vehicle", "", "base_link"])
    pose = build(
        store,
        "geometry_msgs/msg/Pose",
        position=build(store, "geometry_msgs/msg/Point", x=rng.uniform(-9, 9), y=2.0),
        orientation=build(store, "geometry_msgs/msg/Quaternion", z=0.3, w=0.95),
    )
    twist = build(
        store,
        "geometry_msgs/msg/Twist",
        linear=build(store, "geometry_msgs/msg/Vector3", x=rng.uniform(0, 9), z=0.1),
    )
    return build(
        store,
        "nav_msgs/msg/Odometry",
        header=_header(store, ros1, ns, "map" if uniform else rng.choice(["map", "world"])),
        child_frame_id=child,
        pose=build(store, "geometry_msgs/msg/PoseWithCovariance", pose=pose),
        twist=build(store, "geometry_msgs/msg/TwistWithCovariance", twist=twist),
    )


def _claim(store: Any, ros1: bool, rng: random.Random, ns: int, uniform: bool) -> Any:
    from bagfactory import build

    return build(
        store,
        "audit_msgs/msg/TrafficLightClaim",
        header=_header(store, ros1, ns, "map" if uniform else rng.choice(["map", "cam"])),
        has_light=rng.random() < 0.8,
        light_id=rng.randint(0, 9),
        state=rng.randint(0, 6),
        confidence=rng.random(),
    )


def _damage(raw: bytes, rng: random.Random) -> bytes:
    """One of the ways a message goes wrong: bytes overwritten, cut, extended, a length or a
    string made invalid."""
    buf = bytearray(raw)
    how = rng.randrange(5)
    if how == 0 and buf:
        at = rng.randrange(len(buf))
        buf[at : at + 4] = rng.randbytes(4)
    elif how == 1:
        del buf[rng.randrange(len(buf) + 1) :]
    elif how == 2:
        buf += rng.randbytes(rng.randint(1, 9))
    elif how == 3 and len(buf) > 20:
        buf[16:20] = (int.from_bytes(buf[16:20], "little") + 1).to_bytes(4, "little")
    else:
        at = bytes(buf).find(b"map")
        if at >= 0:
            buf[at] = 0xFF  # not UTF-8
    return bytes(buf)


def _feed(
    make: Callable[[Any, bool, random.Random, int, bool], Any], typename: str, ros1: bool
) -> tuple[list[bytes], list[int], Any]:
    rng = random.Random(5 if ros1 else 6)
    store = make_typestore(ros1)
    raws: list[bytes] = []
    for i in range(5 * SMALL_BATCH // 2):  # more than one batch
        ns = (1_700_000_000 + i) * 10**9 + i * 7 if i % 50 else 0  # a few unstamped
        msg = make(store, ros1, rng, ns, uniform=rng.random() < 0.8)
        raw = bytes(
            store.serialize_ros1(msg, typename) if ros1 else store.serialize_cdr(msg, typename)
        )
        if rng.random() < 0.05:
            raw = _damage(raw, rng)
        if not ros1 and rng.random() < 0.01:
            raw = b"\x00\x00" + raw[2:]  # big-endian encapsulation: rosbags' to read
        raws.append(raw)
    return raws, [1000 + i for i in range(len(raws))], store


def _reference(raws: list[bytes], recv: list[int], decode: Callable[[bytes], Any], acc: Any) -> int:
    failed = 0
    for raw, ns in zip(raws, recv, strict=True):
        try:
            msg = decode(raw)
        except Exception:
            failed += 1
            continue
        acc.add(msg, ns)
    return failed


def _decoder(store: Any, ros1: bool, typename: str) -> Callable[[bytes], Any]:
    if ros1:
        return lambda raw: store.deserialize_ros1(raw, typename)
    return lambda raw: store.deserialize_cdr(raw, typename)


def _columns_equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), key


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "cdr"])
@pytest.mark.usefixtures("small_batches")
def test_object_arrays_of_mixed_and_broken_layouts_decode_as_rosbags_does(ros1: bool) -> None:
    raws, recv, store = _feed(_object_array, fastobjects.ARRAY, ros1)
    decode = _decoder(store, ros1, fastobjects.ARRAY)
    acc = fastobjects.ObjectsAcc(store, ros1)
    for raw, ns in zip(raws, recv, strict=True):
        acc.push(raw, ns, decode)
    got = acc.arrays()
    ref = dec.ObjectAcc()
    failed = _reference(raws, recv, decode, ref)
    want = ref.arrays()
    assert acc.failed == failed > 0 and len(acc) == len(ref)
    _columns_equal(
        {"stamps": got.stamps_ns, "starts": got.starts, "counts": got.counts, **got.rows},
        {"stamps": want.stamps_ns, "starts": want.starts, "counts": want.counts, **want.rows},
    )
    # most arrays took the batch path, and mixed layouts made several templates
    assert acc.fast > len(raws) // 2 and acc.slow >= failed and len(acc.templates) > 1


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "cdr"])
@pytest.mark.parametrize(
    ("make", "kind", "legacy"),
    [(_odometry, batch.ODOMETRY, dec.OdometryAcc), (_claim, batch.LIGHT_CLAIM, dec.LightClaimAcc)],
    ids=["odometry", "light_claim"],
)
@pytest.mark.usefixtures("small_batches")
def test_fixed_messages_of_mixed_and_broken_layouts_decode_as_rosbags_does(
    ros1: bool, make: Any, kind: batch.FixedKind, legacy: Any
) -> None:
    raws, recv, store = _feed(make, kind.typename, ros1)
    decode = _decoder(store, ros1, kind.typename)
    assert kind.fits(store.fielddefs)
    acc = batch.FixedAcc(store, ros1, kind)
    for raw, ns in zip(raws, recv, strict=True):
        acc.push(raw, ns, decode)
    ref = legacy()
    failed = _reference(raws, recv, decode, ref)
    _columns_equal(acc.columns(), ref.columns())
    assert acc.failed == failed > 0 and len(acc) == len(ref)
    assert acc.fast > len(raws) // 2 and len(acc.templates) > 1


def test_a_definition_without_a_field_of_the_role_is_left_to_rosbags() -> None:
    """No batch decoder where the log's own definition lacks a field the role reads (the
    role then says what is missing, as before)."""
    store = make_typestore(True)
    defs = dict(store.fielddefs)
    odom = defs["nav_msgs/msg/Odometry"]
    defs["nav_msgs/msg/Odometry"] = (odom[0], [f for f in odom[1] if f[0] != "twist"])
    assert batch.ODOMETRY.fits(store.fielddefs) and not batch.ODOMETRY.fits(defs)
    obj = defs[fastobjects.OBJECT]
    defs[fastobjects.OBJECT] = (obj[0], [f for f in obj[1] if f[0] != "shape"])
    assert fastobjects.fits(store.fielddefs) and not fastobjects.fits(defs)
