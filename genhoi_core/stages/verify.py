"""Stage 3b: physics-verified best-of-N.

Every finished candidate is replayed in MuJoCo
(:func:`~genhoi_core.simulation.check_plausibility`) and, when a text rule is
given, checked for doing what the text asks
(:func:`~genhoi_core.metrics.compliance.text_compliance`). The result is a
plausible candidate first, among those one that follows the text, then the best
score; the verdicts and reasons of all candidates travel with it, so a caller
always learns why nothing passed. Physics comes before the text: a robot cannot
use a demonstration that breaks physics, whatever it shows; and without the text
rule a motionless candidate (nothing touched, nothing to fail) would win.

The score orders candidates by how far they are from plausible: the number of
failed checks first, then a weighted sum of the physical errors (cm, frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from genhoi_core.sequence import HOISequence

# Weights of the physical errors in the score (per cm or per frame); lower is better.
_PENETRATION_WEIGHT = 1.0  # per cm of the deepest body part inside the object
_FLOOR_WEIGHT = 1.0  # per cm of the object below the floor
_FLOATING_WEIGHT = 0.2  # per frame of the longest floating run
_TRACKING_WEIGHT = 0.5  # per cm of mean simulated-object tracking error
_DISAGREEMENT_WEIGHT = 10.0  # per unit of contact-label disagreement (1 - agreement)


@dataclass
class CandidateResult:
    """One of the N candidates of a generation."""

    index: int  # position in the batch
    sequence: HOISequence
    report: object | None  # PlausibilityReport, None when not verified
    score: float  # lower is better; inf when not verified
    chosen: bool = False
    compliance: object | None = None  # ComplianceResult of the text's interaction type, None when not checked

    def to_dict(self) -> dict:
        report = self.report
        out = {"index": self.index, "chosen": self.chosen, "score": None if math.isinf(self.score) else self.score,
               "verdict": report.verdict if report else "unchecked",
               "reasons": list(report.reasons) if report else []}
        if self.compliance is not None:
            out["text_compliance"] = {"interaction": self.compliance.interaction, "passed": bool(self.compliance.passed),
                                      "reason": self.compliance.reason}
        return out

    @property
    def follows_text(self) -> bool:
        return self.compliance is None or bool(self.compliance.passed)


def score(report) -> float:
    """How far a report is from plausible (0 for a plausible one with no error)."""
    tracking = report.tracking_position_error_mean_cm
    tracking = 0.0 if math.isnan(tracking) else tracking
    return (100.0 * len(report.reasons)
            + _PENETRATION_WEIGHT * report.max_penetration_cm
            + _FLOOR_WEIGHT * report.object_floor_penetration_max_cm
            + _FLOATING_WEIGHT * report.longest_floating_run
            + _TRACKING_WEIGHT * tracking
            + _DISAGREEMENT_WEIGHT * (1.0 - report.contact_label_agreement))


def rank(candidate: CandidateResult) -> tuple:
    """Sort key, best first: plausible, then following the text, then the lowest score, then the lowest index."""
    plausible = candidate.report is not None and candidate.report.plausible
    return not plausible, not candidate.follows_text, candidate.score, candidate.index


def choose(candidates: list[CandidateResult]) -> CandidateResult:
    """Mark and return the best candidate (:func:`rank`)."""
    best = min(candidates, key=rank)
    for candidate in candidates:
        candidate.chosen = candidate is best
    return best


def prepare(mesh) -> None:
    """Build and cache the MuJoCo object model that :func:`verify_candidates` will check ``mesh`` with."""
    from genhoi_core.simulation import prepare_object

    prepare_object(mesh)


def verify_candidates(sequences: list[HOISequence], *, mesh=None, thresholds=None, check=None, compliance=None
                      ) -> list[CandidateResult]:
    """Check every sequence in MuJoCo and return them as scored candidates (none chosen yet).

    ``check`` replaces :func:`~genhoi_core.simulation.check_plausibility`
    (same signature), e.g. a check with other settings; ``compliance(sequence)``
    returns the text rule's ComplianceResult (None: not checked).
    """
    if check is None:
        from genhoi_core.simulation import check_plausibility as check
    results = []
    for index, sequence in enumerate(sequences):
        report = check(sequence, thresholds=thresholds, mesh=mesh)
        results.append(CandidateResult(index=index, sequence=sequence, report=report, score=score(report),
                                       compliance=compliance(sequence) if compliance is not None else None))
    return results
