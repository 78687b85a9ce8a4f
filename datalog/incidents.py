"""Derivations into findings: incidents (runs of frames), evidence, confidence, explanations.

The confidence is a support score, not a probability (docs/findings.md): it grows with the
number of independent vehicles behind the finding and is not calibrated against how often
findings are right. Confidence of an incident = coverage × agreement, where
- coverage is the fraction of frames in [first_frame, last_frame] on which the rule fired
  (below 1 only when `gap_frames` > 0 bridged frames without it), and
- agreement = 1 − 0.5^k, with k the mean number of independent vehicles supporting each
  firing frame: a lead-vehicle witness counts 1, a cluster witness counts its members, a
  "no lead" default counts 1 (the ego alone). One lead vehicle gives 0.5, a lead plus a
  cross-flow cluster of 5 gives 0.98: collective behaviour is stronger evidence.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np

from datalog.engine import Row
from datalog.errors import RuleError
from datalog.evidence import generic_evidence
from datalog.findings import ClaimStream, Finding, FrameVerdict
from datalog.pack import FactIndex, RulePack, RuleSpec
from datalog.reason import Derivations, Violation
from datalog.template import TemplateFault, fill_template
from datalog.vocab import LightState


def index_facts(
    facts: Mapping[str, Sequence[Row]], preds: Sequence[str]
) -> dict[str, dict[int | str, list[Row]]]:
    """Predicate -> first argument -> rows, for the evidence lookups."""
    index: dict[str, dict[int | str, list[Row]]] = {}
    for pred in preds:
        by_key: dict[int | str, list[Row]] = {}
        for row in facts.get(pred, ()):
            by_key.setdefault(row[0], []).append(row)
        index[pred] = by_key
    return index


def incidents(violations: Sequence[Violation], gap_frames: int = 0) -> list[list[Violation]]:
    """Runs of one rule on one source where consecutive firings are ≤ gap_frames + 1 apart."""
    if gap_frames < 0:
        raise RuleError(f"gap_frames must be 0 or more, got {gap_frames}")
    groups: dict[tuple[str, str], list[Violation]] = {}
    for v in violations:
        groups.setdefault((v.rule_id, v.source), []).append(v)
    runs: list[list[Violation]] = []
    for key in sorted(groups):
        current: list[Violation] = []
        for v in sorted(groups[key], key=lambda x: x.frame):
            if current and v.frame - current[-1].frame > gap_frames + 1:
                runs.append(current)
                current = []
            current.append(v)
        runs.append(current)
    return runs


def _stamp(stamps_ns: np.ndarray, frame: int) -> int:
    if not 0 <= frame < len(stamps_ns):
        raise RuleError(f"frame {frame} has no time stamp (stamps_ns holds {len(stamps_ns)})")
    return int(stamps_ns[frame])


def _into_log_s(stamps_ns: np.ndarray, frame: int) -> float:
    """Seconds from the log's first frame to `frame`, to the millisecond."""
    return round((_stamp(stamps_ns, frame) - int(stamps_ns[0])) / 1e9, 3)


def _light_id(evidence: Mapping[str, object]) -> str:
    """The `light_id` column: the evidence's `light_ids`, ", "-joined ("" without any)."""
    ids = evidence.get("light_ids")
    return ", ".join(str(i) for i in ids) if isinstance(ids, list | tuple) else ""


def _metres(evidence: Mapping[str, object], key: str) -> float | None:
    value = evidence.get(key)
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return None


def _fill(template: str, fields: Mapping[str, str]) -> str:
    """A template checked at load (datalog.registry) filled with the incident's fields;
    a field the evidence function did not fill is the pack's fault, named here."""
    try:
        return fill_template(template, fields)
    except TemplateFault as fault:
        raise RuleError(f"explanation template {template!r}: {fault.token} {fault.why}") from fault


def _bridged(firing: int, span: int) -> str:
    """Said of an incident that bridged silent frames (`gap_frames` > 0)."""
    if firing >= span:
        return ""
    return f" The rule fired on {firing} of these {span} frames."


def _finding(
    bag: str,
    pack: RulePack,
    spec: RuleSpec,
    run: Sequence[Violation],
    stamps_ns: np.ndarray,
    index: FactIndex,
) -> Finding:
    first, last = run[0].frame, run[-1].frame
    rows = [(v.frame, sub, w) for v in run for sub, w in v.support]
    support = (pack.evidence or generic_evidence)(rows, index)
    coverage = len(run) / (last - first + 1)
    confidence = round(coverage * (1.0 - 0.5**support.weight), 4)
    counts = Counter(sub for _f, sub, _w in rows)
    order = {s.id: i for i, s in enumerate(pack.subrules)}  # ties: the pack's own order
    subs = sorted(counts, key=lambda s: (-counts[s], order.get(s, len(order)), s))
    chain = (*(f"{pack.name}.{s}" for s in subs), spec.id)
    start_s, end_s = _into_log_s(stamps_ns, first), _into_log_s(stamps_ns, last)
    fields = {
        **support.text,
        "claimed": spec.claimed,
        "inferred": spec.inferred,
        "first_frame": str(first),
        "last_frame": str(last),
        "frames": str(last - first + 1),
        "source": run[0].source,
        "rule_id": spec.id,
        "start_s": f"{start_s:.1f}",
        "end_s": f"{end_s:.1f}",
    }
    clauses = [_fill(sub.clause, fields) for s in subs if (sub := pack.subrule(s)) and sub.clause]
    fields["reasons"] = ", and ".join(clauses) if clauses else "the rule " + spec.id + " fired"
    evidence = {**support.evidence, "firing_frames": len(run), "coverage": round(coverage, 4)}
    return Finding(
        bag=bag,
        rule_id=spec.id,
        source=run[0].source,
        first_frame=first,
        last_frame=last,
        start_ns=_stamp(stamps_ns, first),
        end_ns=_stamp(stamps_ns, last),
        claimed=spec.claimed,
        inferred=spec.inferred,
        confidence=confidence,
        explanation=_fill(spec.explanation, fields) + _bridged(len(run), last - first + 1),
        severity=spec.severity,
        chain=chain,
        evidence=evidence,
        start_s=start_s,
        end_s=end_s,
        light_id=_light_id(support.evidence),
        obstacle_x_m=_metres(support.evidence, "obstacle_x_m"),
        obstacle_y_m=_metres(support.evidence, "obstacle_y_m"),
    )


def build_findings(
    bag: str,
    derivations: Derivations,
    stamps_ns: np.ndarray,
    facts: Mapping[str, Sequence[Row]],
    packs: Sequence[RulePack],
    *,
    gap_frames: int = 0,
) -> list[Finding]:
    """One Finding per incident, ordered by first frame, then rule and source."""
    findings: list[Finding] = []
    for pack in packs:
        derived = derivations.packs.get(pack.name)
        if derived is None:
            raise RuleError(f"pack {pack.name} was not part of this reasoning run")
        index = index_facts(facts, pack.requires)
        specs = {r.id: r for r in pack.rule_specs}
        for run in incidents(derived.violations, gap_frames):
            findings.append(_finding(bag, pack, specs[run[0].rule_id], run, stamps_ns, index))
    return sorted(findings, key=lambda f: (f.first_frame, f.rule_id, f.source))


def frame_verdicts(
    derivations: Derivations,
    facts: Mapping[str, Sequence[Row]],
    stamps_ns: np.ndarray,
    streams: Sequence[ClaimStream] | None = None,
    *,
    reasoned: Sequence[int] | None = None,
    findings: Sequence[Finding] = (),
) -> list[FrameVerdict]:
    """Per frame and claim stream: claimed, inferred ("" where no rule infers), corrected.

    The logic wins wherever it infers a value (`corrected` is then the inferred value, also
    where the pack's exceptions keep the claim from being a violation: a light that turns a
    moment later, a claim that lags the light); elsewhere the claim stands. A light stream's
    inferred value is the one a violation on that frame and stream names, else the frame's
    inferred light state; an object stream's is the one its violations name.

    With `streams` every frame of every stream gets a row (`reasoned`: the frames the
    reasoning ran on, None for all); without them, one row per `claim_light` fact, as before.
    `findings` fill the estimated obstacle position on the frames of the findings that give
    one.
    """
    inferred_light = derivations.inferred_light()
    violated: dict[tuple[int, str], str] = {
        (v.frame, v.source): v.inferred for v in derivations.violations() if v.inferred
    }
    if streams is None:
        states = {s.value for s in LightState}
        verdicts = []
        for row in sorted(facts.get("claim_light", ()), key=lambda r: (int(r[0]), str(r[1]))):
            frame, source, claimed = int(row[0]), str(row[1]), str(row[2])
            logic = violated.get((frame, source), "")
            logic = logic if logic in states else inferred_light.get(frame, "")
            verdicts.append(
                FrameVerdict(
                    frame, _stamp(stamps_ns, frame), source, claimed, logic, logic or claimed
                )
            )
        return verdicts
    n = len(stamps_ns)
    on = None if reasoned is None else {int(f) for f in reasoned}
    where = _obstacle_positions(findings)
    verdicts = []
    for stream in sorted(streams, key=lambda s: s.source):
        if len(stream.claimed) != n:
            raise RuleError(
                f"claim stream {stream.source}: {len(stream.claimed)} frames of claims, "
                f"the log has {n}"
            )
        light = stream.kind == "light"
        for frame in range(n):
            logic = violated.get((frame, stream.source), "")
            if light and not logic:
                logic = inferred_light.get(frame, "")
            claimed = stream.claimed[frame]
            light_id = stream.light_ids[frame] if stream.light_ids is not None else 0
            x_y = where.get((frame, stream.source)) if logic else None
            verdicts.append(
                FrameVerdict(
                    frame,
                    int(stamps_ns[frame]),
                    stream.source,
                    claimed,
                    logic,
                    logic or claimed,
                    time_s=_into_log_s(stamps_ns, frame),
                    reasoned=on is None or frame in on,
                    light_id=int(light_id) if light and light_id else None,
                    objects=None if stream.objects is None else int(stream.objects[frame]),
                    obstacle_x_m=None if x_y is None else x_y[0],
                    obstacle_y_m=None if x_y is None else x_y[1],
                )
            )
    return sorted(verdicts, key=lambda v: (v.frame, v.source))


def _obstacle_positions(findings: Sequence[Finding]) -> dict[tuple[int, str], tuple[float, float]]:
    """(frame, source) -> the estimated obstacle position of the finding covering it."""
    out: dict[tuple[int, str], tuple[float, float]] = {}
    for f in findings:
        if f.obstacle_x_m is None or f.obstacle_y_m is None:
            continue
        for frame in range(f.first_frame, f.last_frame + 1):
            out.setdefault((frame, f.source), (f.obstacle_x_m, f.obstacle_y_m))
    return out
