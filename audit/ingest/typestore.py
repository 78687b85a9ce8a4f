"""Typestores that know the project's message types (audit_msgs, carla_msgs, derived_object_msgs).

The `.msg` files ship in `audit/msg/<package>/msg/`. Bags that embed their own definitions are
decoded with those; these stores serve bags that lack them and the simulator's writer.
ROS1 `.bag` files must be written with the Noetic store (a ROS2 store writes wrong md5 sums).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MSG_ROOT = Path(__file__).resolve().parents[1] / "msg"


def msg_files() -> dict[str, Path]:
    """ROS2-style type name (``pkg/msg/Name``) -> its `.msg` file."""
    out: dict[str, Path] = {}
    for path in sorted(MSG_ROOT.glob("*/msg/*.msg")):
        out[f"{path.parent.parent.name}/msg/{path.stem}"] = path
    return out


@cache
def project_types() -> dict[str, object]:
    types: dict[str, object] = {}
    for name, path in msg_files().items():
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), name))
    return types


def make_typestore(ros1: bool = False) -> Typestore:
    """A fresh typestore (Noetic for ROS1, Humble for ROS2) with the project's types added."""
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(project_types())  # type: ignore[arg-type]
    return store
