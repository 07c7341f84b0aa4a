"""``genhoi eval plausibility``: how often default ``genhoi generate`` passes its own MuJoCo check.

Tables 1-3 follow the paper and give the pipeline the ground-truth human motion;
a user gives only a text and a mesh. This evaluation does what the user does:
for each (text, object mesh) it runs :meth:`GenHOIPipeline.generate` with its
defaults (motion from the prior, DDIM-50 with guidance, finishing, best of
``candidates``) and reports the MuJoCo verdict of the returned sequence, the
reasons of the failures, and the physical figures of
:mod:`genhoi_core.metrics.physical`. Sets: the first sequences of the built
test splits (their texts and objects) and the developers' held-out set
(:mod:`genhoi_core.evaluation.heldout`), each seed fixed.
"""

from __future__ import annotations

import collections
import re
import time
from dataclasses import dataclass

import numpy as np

from genhoi_core.metrics.physical import physical_figures


@dataclass(frozen=True)
class PlausibilityItem:
    set_name: str  # "unseen", "cross_dataset", "heldout", ...
    object_name: str
    kind: str  # interaction type (ground-truth type, or the held-out prompt's type)
    text: str
    mesh: object  # ObjectMesh or a mesh file path
    seed: int


def split_items(set_name: str, store, count: int, *, seed: int = 0) -> list[PlausibilityItem]:
    """The first ``count`` (text, object) pairs of a built split; item i uses seed + i."""
    return [PlausibilityItem(set_name=set_name, object_name=record.object_name, kind=record.interaction,
                             text=record.texts[0], mesh=store.mesh(record.object_name), seed=seed + i)
            for i, record in enumerate(store.records[:count])]


def generated_items(set_name: str, split, interaction: str, count: int, *, seed: int = 0) -> list[PlausibilityItem]:
    """``count`` (text, object) pairs of one type on the objects of ``split`` (an EvalSplit), made by the
    generator by name: a type that random draws leave out (so the built splits hold none) is evaluated
    this way. Sequence i is the i-th of the split's dataset seeds (``sequence_seed``) that realises the
    type; item i uses seed + i."""
    from genhoi_core.data.build import sequence_seed
    from genhoi_core.data.generator import sequences_of_type

    seeds = (sequence_seed(split.seed, i, split.split) for i in range(4 * count))
    return [PlausibilityItem(set_name=set_name, object_name=truth.metadata["object_name"], kind=interaction,
                             text=truth.metadata["texts"][0], mesh=truth.object_mesh, seed=seed + i)
            for i, (_, truth) in enumerate(sequences_of_type(interaction, split.split, seeds, count))]


def heldout_plausibility_items(directory, *, per_object: int = 3, seed: int = 0,
                               interaction: str | None = None) -> list[PlausibilityItem]:
    from genhoi_core.evaluation.heldout import heldout_items

    return [PlausibilityItem(set_name="heldout", object_name=it.obj.name, kind=it.interaction, text=it.text,
                             mesh=str(it.obj.path), seed=seed + i)
            for i, it in enumerate(heldout_items(directory, per_object=per_object, interaction=interaction))]


def _reason_kind(reason: str) -> str:
    """A failure reason without its numbers (to count kinds of failure)."""
    return re.split(r"[:(0-9]", reason, maxsplit=1)[0].strip()


def run(pipeline, items: list[PlausibilityItem], *, candidates: int = 4, sampler=None, progress=None,
        motion_source: str | None = None) -> dict:
    """Generate every item with the pipeline's defaults (``sampler``: None = the default DDIM-50 +
    guidance; ``motion_source``: None = the pipeline's default) and collect verdicts and figures per set.

    "follows the text" applies the rule of the item's own interaction type (what the prompt was
    written to ask); "text read as" is the type the pipeline found through the text encoder.
    """
    from genhoi_core.metrics.compliance import text_compliance

    rows = []
    start = time.perf_counter()
    for n, item in enumerate(items):
        t0 = time.perf_counter()
        result = pipeline.generate(item.text, item.mesh, seed=item.seed, candidates=candidates, sampler=sampler,
                                   motion_source=motion_source)
        report = result.report
        read_as = pipeline.text_interaction(item.text)
        rows.append({"set": item.set_name, "object": item.object_name, "kind": item.kind, "text": item.text,
                     "seed": item.seed, "plausible": bool(report.plausible), "reasons": list(report.reasons),
                     "motion_source": result.motion_source, "read_as": read_as,
                     "candidates_plausible": sum(bool(c.report.plausible) for c in result.candidates),
                     "follows_text": bool(text_compliance(result.sequence, interaction=item.kind).passed),
                     "max_penetration_cm": report.max_penetration_cm,
                     "object_floor_penetration_cm": report.object_floor_penetration_max_cm,
                     "longest_floating_run": report.longest_floating_run,
                     **physical_figures(result.sequence), "wall_s": time.perf_counter() - t0})
        if progress is not None:
            progress(n + 1, len(items), rows[-1])
    return {"candidates": candidates, "motion_source": motion_source, "rows": rows, "sets": summarise(rows),
            "wall_s": time.perf_counter() - start}


def summarise(rows: list[dict]) -> dict:
    out = {}
    for name in dict.fromkeys(r["set"] for r in rows):
        mine = [r for r in rows if r["set"] == name]
        reasons = collections.Counter(_reason_kind(x) for r in mine if not r["plausible"] for x in r["reasons"])
        by_kind, text_by_kind = collections.defaultdict(list), collections.defaultdict(list)
        for r in mine:
            by_kind[r["kind"]].append(r["plausible"])
            text_by_kind[r["kind"]].append(r["follows_text"] and r["plausible"])
        out[name] = {
            "count": len(mine), "plausible": float(np.mean([r["plausible"] for r in mine])),
            "candidates_plausible_mean": float(np.mean([r["candidates_plausible"] for r in mine])),
            "follows_text": float(np.mean([r["follows_text"] for r in mine])),
            "plausible_and_follows_text": float(np.mean([r["follows_text"] and r["plausible"] for r in mine])),
            "text_read_correctly": float(np.mean([r["read_as"] == r["kind"] for r in mine])),
            "max_penetration_cm": float(np.max([r["max_penetration_cm"] for r in mine])),
            "object_below_floor_cm_max": float(np.max([r["object_floor_penetration_cm"] for r in mine])),
            "keyframe_seams": float(np.sum([r["keyframe_seams"] for r in mine])),
            "bone_length_range_cm_max": float(np.max([r["bone_length_range_cm"] for r in mine])),
            "untouched_motion_frames": float(np.sum([r["untouched_motion_frames"] for r in mine])),
            "head_below_pelvis_results": int(sum(r["head_below_pelvis_frames"] > 0 for r in mine)),
            "by_kind": {k: float(np.mean(v)) for k, v in sorted(by_kind.items())},
            "text_by_kind": {k: float(np.mean(v)) for k, v in sorted(text_by_kind.items())},
            "failure_reasons": dict(reasons.most_common()),
            "wall_s_mean": float(np.mean([r["wall_s"] for r in mine])),
        }
    return out


def markdown(report: dict, *, command: str) -> str:
    source = report.get("motion_source") or "the pipeline's default"
    lines = [f"Command: `{command}`", "",
             f"`genhoi generate` (motion source: {source}, DDIM-50 + guidance, finishing, best of "
             f"{report['candidates']}); wall time {report['wall_s'] / 60:.1f} min.", "",
             "| set | results | MuJoCo plausible | follows the text | both | text read as its type | "
             "plausible candidates (of N, mean) | max penetration (cm) | object below floor, max (cm) | "
             "seams (frames, total) | bone-length range, max (cm) | untouched motion (frames, total) | "
             "head below pelvis (results) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in report["sets"].items():
        lines.append(f"| {name} | {s['count']} | {s['plausible']:.0%} | {s['follows_text']:.0%} | "
                     f"{s['plausible_and_follows_text']:.0%} | {s['text_read_correctly']:.0%} | "
                     f"{s['candidates_plausible_mean']:.2f} | "
                     f"{s['max_penetration_cm']:.2f} | {s['object_below_floor_cm_max']:.2f} | "
                     f"{s['keyframe_seams']:.0f} | {s['bone_length_range_cm_max']:.3f} | "
                     f"{s['untouched_motion_frames']:.0f} | {s['head_below_pelvis_results']} |")
    for name, s in report["sets"].items():
        lines += ["", f"**{name}**, per interaction type, plausible / plausible and following the text: "
                  + ", ".join(f"{k} {v:.0%} / {s['text_by_kind'][k]:.0%}" for k, v in s["by_kind"].items())]
        if s["failure_reasons"]:
            lines.append("failures: " + "; ".join(f"{k} ({v})" for k, v in s["failure_reasons"].items()))
    return "\n".join(lines) + "\n"
