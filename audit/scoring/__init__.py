"""Scoring findings against the simulator's manifest of injected errors, and frame metrics.

Incident level (`score_findings`): a finding matches an injected error when the claim source
is equal, the error kind fits the finding's rule pack (traffic_light_flip <-> "traffic_light.",
obstacle_missing <-> "obstacle.") and the frame ranges overlap, widened by `tolerance_frames`
on each side (and, when the manifest has a `bag` column, the bag is equal). Per rule pack and
source (plus an "(all)" row per pack):

- ``errors`` / ``errors_evidence``: injected errors, and those marked evidence=true (the log
  holds the behaviour that lets commonsense see them);
- ``tp``: evidence errors matched by at least one finding; ``fn``: evidence errors matched by
  none; ``detected``: errors of either mark matched;
- ``findings``; ``fp``: findings matching no error at all; ``excused``: findings matching only
  evidence=false errors (a real error, just not one the rules are expected to see: not an FP);
- ``precision`` = matched findings / (matched findings + fp), over findings, so an incident
  split in two findings is not penalised; ``recall`` = tp / errors_evidence;
  ``recall_all`` = detected / errors. A ratio with a zero denominator is NaN.

Frame level (`score_frames`): accuracy, precision, recall and F1 of "red" against "not red"
for the paper's Tables 1 and 3 (baseline: the claim; hybrid: the corrected value).

`manifest.py` reads the manifest, `incidents.py` and `frames.py` score, `write.py` writes
eval.csv / eval.md and eval_frames.csv / eval_frames.md; the loop over the logs of `audit eval`
is `audit.evaluate.evaluate_logs`.
"""
