"""Hostile ego clocks (issue 13, item 3): stamps that jump by years or span the 32-bit range
cost time and memory in proportion to the frames, not the span; a clock whose stamps are all
equal, or that repeats every message, is audited with a warning. One subprocess run under a
2 GB address-space limit and a 60 s timeout (tests/hostile.py) audits them all beside a good
log.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from bagfactory import FRAME_PERIOD_NS, START_NS, BagSpec, straight_path, write_bag
from hostile import OBJECTS, assert_partial, good_log, run_cli

FRAMES = 60
JUMP_AT = 30


def _stop_and_go(i: int) -> tuple[float, float, float, float]:
    """The ego stands over frames 5-24 and from frame 40 on: a STOP event on each side of the
    jump, so the clustering sees one behaviour whose events span it."""
    standing = lambda k: 5 <= k < 25 or k >= 40  # noqa: E731
    x_m = 0.5 * sum(not standing(k) for k in range(i))
    return x_m, 0.0, 0.0, 0.0 if standing(i) else 5.0


def _jump(by_ns: int, base_ns: int = START_NS) -> Callable[[int], int]:
    return lambda i: base_ns + i * FRAME_PERIOD_NS + (by_ns if i >= JUMP_AT else 0)


def _log(folder: Path, name: str, **spec: object) -> Path:
    return write_bag(folder / f"{name}.bag", BagSpec(objects=OBJECTS, **spec))  # type: ignore[arg-type]


def test_hostile_clocks_are_audited_with_a_warning_in_bounded_time(tmp_path: Path) -> None:
    straight = straight_path()
    logs = {
        # 4e8 s (12.7 years) between two frames: 2e8 cluster windows of 2 s on the old code
        "jump": _log(
            tmp_path, "jump", frames=FRAMES, ego_path=_stop_and_go, stamp_ns=_jump(4 * 10**17)
        ),
        # from the start of ROS1's signed 32-bit seconds to its end
        "span32": _log(
            tmp_path,
            "span32",
            frames=FRAMES,
            ego_path=_stop_and_go,
            stamp_ns=_jump((2**31 - 100) * 10**9, base_ns=0),
        ),
        "equal": _log(tmp_path, "equal", frames=FRAMES, stamp_ns=lambda i: START_NS),
        # every ego message twice (and every object list with it)
        "twice": _log(
            tmp_path,
            "twice",
            frames=2 * FRAMES,
            ego_path=lambda i: straight(i // 2),
            stamp_ns=lambda i: START_NS + (i // 2) * FRAME_PERIOD_NS,
        ),
    }
    good = good_log(tmp_path)
    run = run_cli([*map(str, logs.values()), str(good)], tmp_path / "out")
    assert_partial(run, logs["jump"], good, "the clock jumps 1 time(s)")
    assert_partial(run, logs["span32"], good, "the clock jumps 1 time(s)")
    assert_partial(run, logs["equal"], good, f"all {FRAMES} stamps are equal")
    assert_partial(run, logs["twice"], good, f"{FRAMES} of {2 * FRAMES} messages repeat")
    assert run.seconds < 30 and run.peak_rss_mb < 1000, (run.seconds, run.peak_rss_mb)
