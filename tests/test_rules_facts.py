"""Hand-written signal facts shared by the reasoning tests (no torch, no bags).

Imported by the other test_rules_* / test_datalog_* files; its one test checks the helpers."""

from __future__ import annotations

Facts = dict[str, list[tuple[int | str, ...]]]

LABELS = "/labels/traffic_light"


def frames(a: int, b: int) -> range:
    return range(a, b + 1)


def red_queue_scene(a: int = 10, b: int = 19, claim: str = "green") -> Facts:
    """The ego waits 3 m before the line behind lead 17 standing at it; the label says `claim`."""
    return {
        "governed": [(f, 5, 300) for f in frames(a, b)],
        "ego_waiting": [(f, 300) for f in frames(a, b)],
        "lead_stopped": [(f, 17, 50) for f in frames(a, b)],
        "claim_light": [(f, LABELS, claim) for f in frames(a, b)],
    }


def green_scene(a: int = 10, b: int = 19, claim: str = "red", lead: bool = True) -> Facts:
    """The ego drives through at 8 m/s behind lead 21 (or alone); the label says `claim`."""
    facts: Facts = {
        "governed": [(f, 5, 800) for f in frames(a, b)],
        "ego_proceeds": [(f, 800, 800) for f in frames(a, b)],
        "claim_light": [(f, LABELS, claim) for f in frames(a, b)],
    }
    if lead:
        facts["lead_proceeds"] = [(f, 21, 900) for f in frames(a, b)]
    return facts


def merge(*parts: Facts) -> Facts:
    out: Facts = {}
    for part in parts:
        for name, rows in part.items():
            out.setdefault(name, []).extend(rows)
    return out


def test_scene_facts_fit_the_signal_vocabulary() -> None:
    from datalog.vocab import check_fact_row

    for scene in (red_queue_scene(), green_scene(), green_scene(lead=False)):
        for name, rows in scene.items():
            for row in rows:
                check_fact_row(name, row)
