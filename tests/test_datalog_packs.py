"""A built-in rule pack is its two files in datalog/packs/: found by scanning the folder."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from datalog import list_packs, load_pack
from datalog.evidence import EVIDENCE

ROOT = Path(__file__).resolve().parents[1]

DL = "bad(F, S, 'sub', V) <= claim_light(F, S, 'green') & lead_stopped(F, V, D) & (D < {gap_cm})\n"
TOML = """
[pack]
name = "extra"
description = "a pack added as two files"
requires = ["claim_light", "lead_stopped"]

[params.gap_cm]
default = 300
unit = "cm"
description = "a gap"

[[rules]]
id = "extra.bad_claim"
head = "bad"
severity = "warning"
claimed = "green"
inferred = "red"
explanation = "Claimed {{claimed}} from {{first_frame}}."
"""


def _built_in() -> list[str]:
    return sorted(p.stem for p in (ROOT / "datalog" / "packs").glob("*.dl"))


def test_the_built_in_packs_name_their_evidence_function() -> None:
    assert {"obstacle", "traffic_light"} <= set(_built_in()) <= set(list_packs())
    for name in ("obstacle", "traffic_light"):
        assert load_pack(name).evidence is EVIDENCE[name]


def test_a_new_built_in_pack_is_two_files(tmp_path: Path) -> None:
    # datalog imports nothing from the project: a copy of the folder is a whole datalog
    shutil.copytree(ROOT / "datalog", tmp_path / "datalog")
    (tmp_path / "datalog" / "packs" / "extra.dl").write_text(DL, encoding="utf-8")
    (tmp_path / "datalog" / "packs" / "extra.toml").write_text(TOML, encoding="utf-8")
    code = (
        "import datalog; from datalog import list_packs, load_pack; "
        "print(datalog.__file__); print(*list_packs()); "
        "print(load_pack('extra').params)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    where, names, params = proc.stdout.splitlines()
    assert Path(where).is_relative_to(tmp_path)
    assert names.split() == sorted([*_built_in(), "extra"])
    assert params == "{'gap_cm': 300}"
