"""A run's verdict and findings: the one rule set, applied to every run as it is read.

`judge` gives `verdict` (`ok`, `missed`, `failed`; None while running) and `findings`, one
sentence each, from the run's status, reason, reference, metrics and `forced`:

- failed: the run was aborted ("aborted: <reason>"), or a completed step ended more than
  FAILED_ERROR_DEG from its target ("ended 19.0° from the target"; the mean error over the
  last second, `steady_state_error_deg`).
- missed: the run was stopped ("stopped: <reason>"); a completed step never settled
  within ±1° ("never settled within ±1°": `settle_1deg_s` null), overshot more than
  MISSED_OVERSHOOT ("overshoot 55 %"; steps of at least MIN_JUDGED_STEP_DEG) or ended more
  than 1° from its target; any run held the current limit more than MISSED_LIMIT_SHARE of
  the time ("at the current limit 78 % of the time").
- ok: none of these.
- A run started past an unstable pre-flight says so ("forced past an unstable pre-flight")
  whatever its verdict.

A step is a run of a `step` reference, or an imported run (judged as a step to the final
value of its own reference channel). Periodic references, identification experiments and
aborted or stopped runs are judged by their end and the current limit only. A metric an
older run did not store is not judged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

from backend.simulation.metrics import SETTLE_BAND_DEG

Verdict = Literal["ok", "missed", "failed"]

FAILED_ERROR_DEG = 5.0
MISSED_OVERSHOOT = 0.2
MISSED_LIMIT_SHARE = 0.5
MIN_JUDGED_STEP_DEG = 2.0
"""Overshoot is a fraction of the step: below this, noise alone would make it large."""
STEP_REFERENCES = ("step", "imported")
SETTLING_KEYS = ("settling_time_s", "settle_1deg_s", "second_strain_settling_time_s")


def honest_metrics(status: str, metrics: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """`metrics` with no settling time for a run that did not complete its duration (its
    end was not seen): the rule stored runs are written with and old ones read with."""
    if metrics is None:
        return None
    if status == "completed" and metrics.get("complete", True) is not False:
        return dict(metrics)
    return {**metrics, **{key: None for key in SETTLING_KEYS if key in metrics}}


def judge(
    status: str,
    reason: str | None,
    reference: Mapping[str, Any],
    metrics: Mapping[str, Any] | None,
    forced: bool = False,
) -> tuple[Verdict | None, list[str]]:
    """(verdict, findings) of a run (see the module); (None, []) while it runs."""
    if status == "running":
        return None, []
    failed: list[str] = []
    missed: list[str] = []
    if status == "aborted":
        failed.append(f"aborted: {reason or 'no reason given'}")
    elif status == "stopped":
        missed.append(f"stopped: {reason or 'by the operator'}")
    m = honest_metrics(status, metrics) or {}
    if reference.get("type") in STEP_REFERENCES and m and status == "completed":
        _judge_step(m, failed, missed)
    share = m.get("current_limit_fraction")
    if share is not None and share > MISSED_LIMIT_SHARE:
        missed.append(f"at the current limit {100 * share:.0f} % of the time")
    findings = failed + missed
    if forced:
        findings.append("forced past an unstable pre-flight")
    return ("failed" if failed else "missed" if missed else "ok"), findings


def _judge_step(m: Mapping[str, Any], failed: list[str], missed: list[str]) -> None:
    if "settle_1deg_s" in m and m["settle_1deg_s"] is None:
        missed.append(f"never settled within ±{SETTLE_BAND_DEG:g}°")
    step = m.get("step_deg")
    overshoot = m.get("overshoot")
    judged = step is None or not math.isfinite(step) or abs(step) >= MIN_JUDGED_STEP_DEG
    if overshoot is not None and judged and overshoot > MISSED_OVERSHOOT:
        missed.append(f"overshoot {100 * overshoot:.0f} %")
    error = m.get("steady_state_error_deg")
    if error is not None and abs(error) > SETTLE_BAND_DEG:
        sentence = f"ended {abs(error):.1f}° from the target"
        (failed if abs(error) > FAILED_ERROR_DEG else missed).append(sentence)
