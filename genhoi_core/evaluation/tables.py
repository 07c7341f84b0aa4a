"""``genhoi eval``: analogues of the paper's Tables 1-5 on this repository's synthetic splits.

* Tables 1-3: seen objects, unseen categories, cross-dataset objects; rows GenHOI,
  GenHOI-GT (ground-truth keyframes), w/o CA and keyframe interpolation.
* Table 4: the number of keyframes K in {1, 3, 5, 8}.
* Table 5: conditioning strategies (KNN vs uniform point sampling, cross-attention
  vs additive embedding fusion).

Tables 1-3 use the shipped models. Tables 4-5 compare ContactDM variants trained
with one equal budget (``scripts/train_ablations.sh``), K = 5 included, so that the
rows differ only by the ablated part. Every number is a mean over the first
``num_sequences`` sequences of a split; sequence ``i`` is generated with seed
``plan.seed + i``. FID and R-precision come from the contrastive text-motion
extractor (:mod:`genhoi_core.evaluation.text_motion`): FID against the
``reference_sequences`` ground-truth motions of the split.

Beside :func:`~genhoi_core.metrics.evaluate_sequence` every row gets (:func:`extra_metrics`):
foot sliding with the floor estimated from static toe heights as CHOIS does (the z = 0
variant stays beside it), O_obj minimised over the object's symmetry group, and text
compliance -- the rule of the interaction type the text asks for (found through the text
encoder, :mod:`genhoi_core.metrics.compliance`), reported overall and per type, with the
ground-truth sequences' own compliance as the reference row.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

from genhoi_core.errors import GenHOIError
from genhoi_core.fileio import atomic_write_text
from genhoi_core.metrics import aggregate, evaluate_sequence
from genhoi_core.metrics import compliance as _compliance
from genhoi_core.metrics import motion as _motion
from genhoi_core.metrics.physical import physical_figures
from genhoi_core.metrics.symmetry import symmetry_group
from genhoi_core.progress import track

from . import text_motion as tm
from .generation import METHODS, generate_methods, sampler_options


@dataclass(frozen=True)
class EvalSplit:
    name: str  # table name of the split
    split: str  # object split of genhoi_core.data.objects
    seed: int  # dataset seed of `genhoi data build`


TEST_SPLITS = (EvalSplit("seen", "seen", 1), EvalSplit("unseen", "unseen", 2),
               EvalSplit("cross_dataset", "cross_dataset", 3))

#: Table 4 and 5 rows: variant name -> (label, checkpoint directory name).
KEYFRAME_ROWS = {"k1": "K = 1", "k3": "K = 3", "k5": "K = 5", "k8": "K = 8"}
CONDITIONING_ROWS = {"additive": "KNN + embedding fusion (additive)",
                     "uniform": "uniform sampling + cross-attention",
                     "k5": "KNN + cross-attention (GenHOI)"}
ABLATIONS = tuple(dict.fromkeys([*KEYFRAME_ROWS, *CONDITIONING_ROWS]))
#: Rows of Tables 1-3 from ablation checkpoints, evaluated on every split when their checkpoint exists:
#: the paper's w/o CA (ContactDM without the contact-aware encoder, given the same stage-1 keyframe
#: poses) and the full model trained alongside it with the same data and budget, to compare it with.
MAIN_ABLATION_ROWS = {"wo_ca_reference": "GenHOI, equal-budget run (reference for the next row)",
                      "wo_ca_keyframes": "GenHOI w/o CA (no contact-aware encoder; stage-1 keyframes)"}


@dataclass(frozen=True)
class EvalPlan:
    num_sequences: int = 64  # generated sequences per split (two R-precision batches)
    ablation_splits: tuple[str, ...] = ("seen", "unseen")  # splits of Tables 4-5
    reference_sequences: int = 200  # ground-truth sequences per split (built; FID reference)
    steps: int = 10  # DDIM steps, with reconstruction guidance
    seed: int = 0  # sequence i uses seed + i
    interactions: tuple[str, ...] = ()  # only test sequences of these types (empty: all)
    candidates: int = 4  # best-of-N of each generated row (1 with finishing off: the stage-2 pipeline)
    finishing: bool = True  # stage 3 finishing of every candidate

    def __post_init__(self):
        if not 2 <= self.num_sequences <= self.reference_sequences:
            raise GenHOIError(f"num_sequences must be in [2, reference_sequences={self.reference_sequences}], "
                              f"got {self.num_sequences}")
        names = {s.name for s in TEST_SPLITS}
        if not set(self.ablation_splits) <= names:
            raise GenHOIError(f"ablation_splits must be among {sorted(names)}, got {self.ablation_splits}")
        from genhoi_core.data.types import INTERACTIONS

        unknown = sorted(set(self.interactions) - set(INTERACTIONS))
        if unknown:
            raise GenHOIError(f"unknown interaction type(s) {unknown}; valid: {', '.join(INTERACTIONS)}")
        if isinstance(self.candidates, bool) or not isinstance(self.candidates, int) or not 1 <= self.candidates <= 16:
            raise GenHOIError(f"candidates must be an integer in [1, 16], got {self.candidates!r}")

    @classmethod
    def quick(cls) -> "EvalPlan":
        return cls(num_sequences=8, ablation_splits=("unseen",), reference_sequences=64)


def ensure_split(data_dir: Path, split: EvalSplit, num: int) -> Path:
    """The built test split under ``data_dir`` (built now, deterministically, if absent)."""
    from genhoi_core.data.build import build_dataset

    path = data_dir / f"test_{split.name}"
    manifest_path = path / "manifest.json"
    if not manifest_path.exists():
        build_dataset(path, num=num, seed=split.seed, split=split.split)
    manifest = json.loads(manifest_path.read_text())
    if (manifest["split"], manifest["seed"]) != (split.split, split.seed) or manifest["num_sequences"] < num:
        raise GenHOIError(f"{path} holds {manifest['num_sequences']} sequences of split {manifest['split']!r} "
                          f"seed {manifest['seed']}; the evaluation needs >= {num} of {split.split!r} seed "
                          f"{split.seed}: remove it or pass another --data-dir")
    return path


def plausibility_metrics(seq) -> dict[str, float]:
    """The MuJoCo verdict (1 plausible / 0 not) of ``seq`` and its seam / bone / untouched figures."""
    from genhoi_core.simulation import check_plausibility

    return {"plausible": float(check_plausibility(seq).plausible), **physical_figures(seq)}


def extra_metrics(seq, gt, interaction: str) -> dict[str, float]:
    """CHOIS-floor foot sliding (cm), symmetry-aware O_obj (unitless), text compliance (0/1) and the
    physical figures (:func:`plausibility_metrics`) of ``seq``."""
    floor = _motion.estimate_floor_height_m(seq.joints)
    return {**plausibility_metrics(seq),
            "foot_sliding_chois_cm": _motion.foot_sliding_cm(seq.joints, floor_height_m=floor),
            "chois_floor_height_m": floor,
            "o_obj_sym": _motion.object_rotation_error_symmetric(seq.object_rot, gt.object_rot,
                                                                 symmetry_group(gt.object_mesh)),
            "text_compliance": float(_compliance.text_compliance(seq, interaction=interaction).passed)}


def _object_nouns(seq) -> tuple[str, ...]:
    """The library object's noun phrases (what its texts call it), or () for an unknown object."""
    from genhoi_core.data.objects import get_object

    try:
        return tuple(get_object(seq.metadata["object_name"]).nouns)
    except (KeyError, GenHOIError):
        return ()


def compliance_by_type(rows, interactions) -> dict[str, dict]:
    """``{type: {"rate": fraction passed, "count": sequences}}`` from per-sequence ``text_compliance``."""
    out: dict[str, dict] = {}
    for row, kind in zip(rows, interactions):
        entry = out.setdefault(kind, {"passed": 0, "count": 0})
        entry["passed"] += int(row["text_compliance"] > 0.5)
        entry["count"] += 1
    return {k: {"rate": v["passed"] / v["count"], "count": v["count"]} for k, v in sorted(out.items())}


def _method_metrics(generated, ground_truth, *, extractor, reference, text, interactions) -> dict:
    """Per-sequence metrics averaged, plus FID against ``reference`` and R-precision with ``text``."""
    rows = [{**evaluate_sequence(seq, gt), **extra_metrics(seq, gt, kind)}
            for seq, gt, kind in zip(generated, ground_truth, interactions)]
    result = aggregate(rows)
    result["compliance_by_type"] = compliance_by_type(rows, interactions)
    if extractor is not None:
        motion = tm.motion_embeddings(extractor, generated)
        result["mean"].update(fid=tm.frechet_distance(motion, reference),
                              r_precision_top3=tm.r_precision(text, motion, top_k=3))
    return result


class TableRunner:
    """Generates every row of every table once and keeps the per-method results."""

    def __init__(self, pipeline, *, plan: EvalPlan, extractor=None, ablation_dir: Path | None = None,
                 progress: bool = True):
        self.pipeline, self.plan, self.extractor, self.progress = pipeline, plan, extractor, progress
        self.classifier = _compliance.TextClassifier(pipeline.text_encoder)
        self.ground_truth_compliance: dict[str, dict] = {}  # split -> the ground truth's own compliance
        self.ablations = {}
        if ablation_dir is not None:
            self.ablations = {v: pipeline.with_contactdm(ablation_dir / v) for v in (*ABLATIONS, *MAIN_ABLATION_ROWS)
                              if (ablation_dir / v / "model.safetensors").exists()}

    def evaluate_split(self, name: str, store) -> dict:
        plan = self.plan
        sampler = sampler_options(plan.steps)
        chosen = [i for i, r in enumerate(store.records) if not plan.interactions or r.interaction in plan.interactions]
        gt = [store.sequence(i) for i in chosen[:plan.num_sequences]]
        interactions = [self.classifier.classify([s.text], nouns=_object_nouns(s))[0] for s in gt]
        self.ground_truth_compliance[name] = compliance_by_type(
            [{"text_compliance": float(_compliance.text_compliance(s, interaction=k).passed)}
             for s, k in zip(gt, interactions)], interactions)
        ablations = {v: p for v, p in self.ablations.items() if v in MAIN_ABLATION_ROWS or name in plan.ablation_splits}
        generated: dict[str, list] = {m: [] for m in (*METHODS, *ablations)}
        for i, seq in enumerate(track(gt, total=len(gt), desc=f"eval {name}", unit="seq", enabled=self.progress)):
            options = {"candidates": plan.candidates, "finishing": plan.finishing}
            for method, out in generate_methods(self.pipeline, seq, sampler=sampler, seed=plan.seed + i,
                                                **options).items():
                generated[method].append(out)
            for variant, pipeline in ablations.items():
                out = generate_methods(pipeline, seq, sampler=sampler, seed=plan.seed + i, methods=("genhoi",),
                                       **options)
                generated[variant].append(out["genhoi"])
        reference = text = None
        if self.extractor is not None:  # the first num_sequences of the reference set are gt
            rest = [store.sequence(i) for i in range(plan.num_sequences, plan.reference_sequences)]
            reference = tm.motion_embeddings(self.extractor, gt + rest)
            text = tm.text_embeddings(self.extractor, self.pipeline.text_encoder.encode([s.text for s in gt]))
        return {method: _method_metrics(seqs, gt, extractor=self.extractor, reference=reference, text=text,
                                        interactions=interactions)
                for method, seqs in generated.items() if seqs}


def run_tables(plan: EvalPlan, *, data_dir: str | Path, weights_dir=None, ablation_dir=None,
               extractor_dir=None, progress: bool = True) -> dict:
    """Every table's numbers: ``{"plan", "splits", "results": {split: {row: aggregate}}, "wall_s"}``."""
    from genhoi_core.data.store import HOIStore
    from genhoi_core.pipeline import DEFAULT_WEIGHTS_DIR, GenHOIPipeline

    start = time.perf_counter()
    data_dir = Path(data_dir)
    weights = Path(weights_dir) if weights_dir else DEFAULT_WEIGHTS_DIR
    ablation_dir = Path(ablation_dir) if ablation_dir else weights / "ablations"
    extractor_path = Path(extractor_dir) if extractor_dir else weights / "textmotion_small"
    pipeline = GenHOIPipeline.from_pretrained(weights)
    extractor = tm.load_text_motion(extractor_path) if extractor_path.exists() else None
    runner = TableRunner(pipeline, plan=plan, extractor=extractor, ablation_dir=ablation_dir, progress=progress)
    results, splits = {}, {}
    for split in TEST_SPLITS:
        path = ensure_split(data_dir, split, plan.reference_sequences)
        splits[split.name] = {"path": str(path), **dataclasses.asdict(split)}
        results[split.name] = runner.evaluate_split(split.name, HOIStore(path))
    return {"plan": dataclasses.asdict(plan), "splits": splits, "results": results,
            "ablation_variants": sorted(runner.ablations), "has_motion_metrics": extractor is not None,
            "ground_truth_compliance": runner.ground_truth_compliance,
            "wall_s": time.perf_counter() - start}


# --------------------------------------------------------------------------- Markdown

_MOTION = (("foot_sliding_chois_cm", "FS (cm, CHOIS floor)"), ("foot_sliding_cm", "FS (cm, z = 0)"),
           ("r_precision_top3", "R_prec (top 3)"), ("fid", "FID"))
_INTERACTION = (("contact_precision", "C_prec"), ("contact_recall", "C_rec"), ("contact_f1", "C_F1"),
                ("contact_fraction", "C%"), ("p_hand_cm", "P_hand (cm)"))
_GT_DIFFERENCE = (("mpjpe_cm", "MPJPE (cm)"), ("t_root_cm", "T_root (cm)"), ("t_obj_cm", "T_obj (cm)"),
                  ("o_obj", "O_obj"), ("o_obj_sym", "O_obj (sym.)"))
_TEXT = (("text_compliance", "text compliance"),)
_PHYSICS = (("plausible", "MuJoCo plausible (fraction)"), ("keyframe_seams", "seams (frames)"),
            ("bone_length_range_cm", "bone-length range (cm)"), ("untouched_motion_frames", "untouched motion (frames)"),
            ("head_below_pelvis_frames", "head below pelvis (frames)"))
_MAIN_LABELS = {"genhoi": "GenHOI (full)", "genhoi_gt": "GenHOI-GT", **MAIN_ABLATION_ROWS,
                "wo_ca": "text + object prior (no keyframes; the former w/o CA row)",
                "interpolation": "keyframe interpolation (linear + slerp)"}


def _table(rows: dict[str, str], methods: dict, columns) -> list[str]:
    lines = ["| method | " + " | ".join(label for _, label in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for key, label in rows.items():
        if key not in methods:
            continue
        mean = methods[key]["mean"]
        cells = [f"{mean[c]:.3g}" if c in mean else "n/a" for c, _ in columns]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def _compliance_table(split: str, methods: dict, ground_truth: dict | None) -> list[str]:
    """Per-type text compliance of the Tables 1-3 rows (and the ground truth), one split."""
    rows = [(label, methods[key]["compliance_by_type"]) for key, label in _MAIN_LABELS.items()
            if key in methods and "compliance_by_type" in methods[key]]
    if ground_truth:
        rows.append(("ground truth (the rule on the test data)", ground_truth))
    kinds = sorted({k for _, by_type in rows for k in by_type})
    if not kinds:
        return []
    counts = next(by_type for _, by_type in rows)
    lines = [f"Text compliance per interaction type ({split}; type from the text via the text encoder):", "",
             "| method | " + " | ".join(f"{k} (n={counts[k]['count']})" if k in counts else k for k in kinds) + " |",
             "|---|" + "---|" * len(kinds)]
    for label, by_type in rows:
        lines.append(f"| {label} | " + " | ".join(f"{by_type[k]['rate']:.2f}" if k in by_type else "n/a"
                                                 for k in kinds) + " |")
    return lines


def tables_markdown(report: dict, *, command: str) -> str:
    plan = report["plan"]
    results = report["results"]
    columns = (*_MOTION, *_INTERACTION, *_GT_DIFFERENCE, *_TEXT)
    out = [f"Command: `{command}`", "",
           f"{plan['num_sequences']} sequences per split (seeds {plan['seed']}..{plan['seed'] + plan['num_sequences'] - 1}),"
           f" DDIM-{plan['steps']} + guidance; FID against {plan['reference_sequences']} ground-truth motions of the "
           f"split; synthetic data (`genhoi data build`, splits: "
           + ", ".join(f"{n} seed {s['seed']}" for n, s in report["splits"].items())
           + f"); GenHOI rows: best of {plan.get('candidates', 4)}, finishing "
           + ("on" if plan.get("finishing", True) else "off")
           + (f"; only {', '.join(plan['interactions'])}" if plan.get("interactions") else "")
           + f"; wall time {report['wall_s'] / 60:.1f} min.", ""]
    titles = {"seen": "Table 1: seen objects", "unseen": "Table 2: unseen object categories",
              "cross_dataset": "Table 3: cross-dataset objects (pybullet_data)"}
    for split, title in titles.items():
        out += [f"### {title}", "", *_table(_MAIN_LABELS, results[split], columns), "",
                "Physical plausibility (MuJoCo check of every generated sequence; seams, bone-length range and "
                "untouched motion as in genhoi_core.metrics.physical):", "",
                *_table(_MAIN_LABELS, results[split], _PHYSICS), "",
                *_compliance_table(split, results[split], report.get("ground_truth_compliance", {}).get(split)), ""]
    for split in plan["ablation_splits"]:
        if not all(v in results[split] for v in ABLATIONS):
            out += [f"### Tables 4-5 ({split}): ablation checkpoints missing (`scripts/train_ablations.sh`)", ""]
            continue
        out += [f"### Table 4: number of keyframes K ({split}, equal training budget)", "",
                *_table(KEYFRAME_ROWS, results[split], (*_INTERACTION, *_GT_DIFFERENCE)), "",
                f"### Table 5: conditioning strategies ({split}, equal training budget)", "",
                *_table(CONDITIONING_ROWS, results[split], (*_INTERACTION, *_GT_DIFFERENCE)), ""]
    if not report["has_motion_metrics"]:
        out += ["FID and R-precision: n/a (no text-motion extractor weights found).", ""]
    return "\n".join(out)


def write_report(report: dict, out_dir: str | Path, *, command: str) -> tuple[Path, Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out / "tables.json", out / "tables.md"
    atomic_write_text(json_path, json.dumps({**report, "command": command}, indent=2))
    atomic_write_text(md_path, tables_markdown(report, command=command))
    return json_path, md_path

