"""A rule pack's templates are data: `{name}` fields only, each checked as the pack loads."""

from __future__ import annotations

from pathlib import Path

import pytest

from datalog import RuleError, load_pack
from datalog.registry import PACK_DIR
from datalog.template import TemplateFault, fill_template

EXPLANATION = (
    'explanation = "Claimed {claimed} for light {light_ids} from frame {first_frame} to '
    '{last_frame} ({start_s} s to {end_s} s into the log), but {reasons}."'
)
CLAUSE = (
    'clause = "the ego braked to a stand at the stop line, first in its lane, '
    'with nothing in its path"'
)


def _edit(text: str, edit: tuple[str, str]) -> str:
    old, new = edit
    assert old in text
    return text.replace(old, new, 1)


def _pack(
    tmp_path: Path, toml_edit: tuple[str, str] = ("", ""), dl_edit: tuple[str, str] = ("", "")
) -> Path:
    """A copy of traffic_light with one text replaced in its TOML and/or its .dl."""
    toml = (PACK_DIR / "traffic_light.toml").read_text(encoding="utf-8")
    toml = toml.replace("[pack]\n", '[pack]\nevidence = "traffic_light"\n', 1)
    dl = (PACK_DIR / "traffic_light.dl").read_text(encoding="utf-8")
    toml, dl = _edit(toml, toml_edit), _edit(dl, dl_edit)
    (tmp_path / "traffic_light.toml").write_text(toml, encoding="utf-8")
    (tmp_path / "traffic_light.dl").write_text(dl, encoding="utf-8")
    return tmp_path / "traffic_light.dl"


HOSTILE = [
    "{claimed:>50000000}",  # a width: 50 MB per finding
    "{claimed!r}",  # a conversion
    "{claimed!s:>9}",
    "{claimed.__class__}",  # attribute access
    "{claimed.__class__.__mro__[1].__subclasses__}",
    "{claimed[0]}",  # indexing
    "{}",  # positional
    "{0}",
    "{claimed",  # unclosed: the token runs to the next brace
    "claimed}",  # a lone closing brace: the token is "}"
]


@pytest.mark.parametrize("token", HOSTILE)
def test_a_hostile_explanation_is_rejected_at_load_naming_file_key_and_token(
    tmp_path: Path, token: str
) -> None:
    explanation = f'explanation = "Claimed {token} from frame {{first_frame}}."'
    path = _pack(tmp_path, (EXPLANATION, explanation))
    with pytest.raises(RuleError) as caught:
        load_pack(path)
    message = str(caught.value)
    assert "\n" not in message
    assert str(tmp_path / "traffic_light.toml") in message
    assert "traffic_light.green_contradicted explanation" in message
    named = {"{claimed": "'{claimed from frame '", "claimed}": "'}'"}.get(token, repr(token))
    assert f"bad template token {named}" in message


@pytest.mark.parametrize("token", ["{ego_dist_m:>50000000}", "{lead_ids!r}", "{lead_ids[0]}"])
def test_a_hostile_clause_is_rejected_at_load(tmp_path: Path, token: str) -> None:
    path = _pack(tmp_path, (CLAUSE, f'clause = "the ego braked {token} at the stop line"'))
    with pytest.raises(
        RuleError, match=r"\[\[subrules\]\] red_stopping clause: bad template token"
    ):
        load_pack(path)


def test_a_format_spec_in_a_dl_placeholder_is_rejected_naming_the_line(tmp_path: Path) -> None:
    path = _pack(tmp_path, dl_edit=("{max_lead_gap_cm}", "{max_lead_gap_cm:>5000}"))
    with pytest.raises(
        RuleError, match=r"traffic_light\.dl line 11: bad placeholder '\{max_lead_gap_cm:>5000\}'"
    ):
        load_pack(path)


def test_escaped_braces_and_plain_fields_still_work(tmp_path: Path) -> None:
    explanation = 'explanation = "Claimed {{literally}} {claimed} from {first_frame}."'
    pack = load_pack(_pack(tmp_path, (EXPLANATION, explanation)))
    spec = pack.rule("traffic_light.green_contradicted")
    assert spec is not None
    assert fill_template(spec.explanation, {"claimed": "green", "first_frame": 3}) == (
        "Claimed {literally} green from 3."
    )


def test_fill_never_formats_the_values() -> None:
    # a value is text put in place, never a format string itself
    assert fill_template("{a}", {"a": "{b:>99}"}) == "{b:>99}"
    with pytest.raises(TemplateFault):
        fill_template("{a}", {})
