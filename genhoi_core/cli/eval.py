"""``genhoi eval``: measured numbers, each from one rerunnable command."""

from __future__ import annotations

import json
from pathlib import Path

from genhoi_core.fileio import atomic_write_text

_SPLIT_HELP = "held-out dataset dirs as NAME=DIR (e.g. unseen=data/test_unseen); repeatable"


_TABLES_DESCRIPTION = """\
Without a subcommand: the analogues of the paper's Tables 1-5 on this repository's synthetic
test splits (seen objects seed 1, unseen categories seed 2, cross-dataset objects seed 3),
built into --data-dir if absent. Tables 1-3: GenHOI, GenHOI-GT, w/o CA and keyframe
interpolation with the shipped weights; Tables 4-5: the K and conditioning ablations trained
with an equal budget (weights/ablations, scripts/train_ablations.sh). Metrics: FS, top-3
R-precision and FID (text-motion extractor), contact P/R/F1 and C%, P_hand, MPJPE, T_root,
T_obj (cm), O_obj (unitless). Seeds are fixed; writes OUT/tables.md and OUT/tables.json.
Full run: 64 sequences per split, ablations on seen + unseen (about 10 min on 2 CPU cores);
--quick: 8 sequences, ablations on unseen only (a few minutes)."""


def add_parser(subparsers) -> None:
    import argparse

    parser = subparsers.add_parser("eval", help="evaluate the networks on held-out synthetic splits (Tables 1-5)",
                                   description=_TABLES_DESCRIPTION,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=None, metavar="DIR", help="write tables.md and tables.json here")
    parser.add_argument("--quick", action="store_true", help="the small plan (8 sequences per split)")
    parser.add_argument("--num-sequences", type=int, default=None, metavar="N",
                        help="generated sequences per split (default: 64, --quick 8)")
    parser.add_argument("--data-dir", default=None, metavar="DIR",
                        help="where the test splits are (built there if absent) (default: OUT/data)")
    parser.add_argument("--weights", default=None, metavar="DIR", help="weights dir (default: the shipped weights)")
    parser.add_argument("--interactions", default="", metavar="LIST",
                        help="comma-separated interaction types: evaluate only test sequences of these "
                             "(default: all)")
    parser.add_argument("--candidates", type=int, default=4, metavar="N",
                        help="best-of-N of the GenHOI rows (default 4, as genhoi generate)")
    parser.add_argument("--no-finishing", action="store_true",
                        help="GenHOI rows without stage 3's finishing (with --candidates 1: the stage-2 "
                             "output, the pipeline before stage 3)")
    parser.add_argument("--ablation-weights", default=None, metavar="DIR",
                        help="ContactDM ablation checkpoints {k1,k3,k5,k8,uniform,additive} "
                             "(default: WEIGHTS/ablations)")
    parser.add_argument("--seed", type=int, default=0, help="base seed: sequence i uses seed + i (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.set_defaults(func=_tables)
    commands = parser.add_subparsers(dest="eval_command", metavar="SUBCOMMAND", required=False)
    anchor = commands.add_parser(
        "anchornet", help="stage 1: object pose at keyframes vs mean-hand and nearest-neighbour baselines",
        description="Evaluate Object-AnchorNet on the keyframes (20/40/60/80/100) of every sequence of each "
                    "split, next to two baselines (object at the mean hand position in canonical orientation; "
                    "nearest-neighbour body-pose retrieval from the training frames). Prints a Markdown table "
                    "and writes JSON.")
    anchor.add_argument("--weights", default=None, help="AnchorNet checkpoint dir (default: shipped anchornet_small)")
    anchor.add_argument("--train", required=True, metavar="DIR", help="training dataset (for the retrieval baseline)")
    anchor.add_argument("--split", action="append", required=True, metavar="NAME=DIR", help=_SPLIT_HELP)
    anchor.add_argument("--max-sequences", type=int, default=60, help="sequences per split (default 60)")
    anchor.add_argument("--retrieval-sequences", type=int, default=300,
                        help="training sequences indexed by the retrieval baseline (default 300)")
    anchor.add_argument("--out", default=None, help="write results JSON and Markdown here")
    anchor.set_defaults(func=_anchornet)
    gen = commands.add_parser(
        "generation", help="stage 2: full sequences vs GenHOI-GT, w/o CA and keyframe interpolation",
        description="Generate every held-out sequence from its text, object and ground-truth human motion "
                    "with each method (genhoi, genhoi_gt, wo_ca, interpolation) and report the CHOIS/GenHOI "
                    "metrics against the ground truth (contact P/R/F1 and C%, P_hand, foot sliding, MPJPE, "
                    "T_root, T_obj in cm; O_obj unitless). Seeds are fixed; prints Markdown, writes JSON.")
    gen.add_argument("--weights", default=None, help="weights dir (default: the shipped weights)")
    gen.add_argument("--split", action="append", required=True, metavar="NAME=DIR", help=_SPLIT_HELP)
    gen.add_argument("--max-sequences", type=int, default=20, help="sequences per split (default 20)")
    gen.add_argument("--steps", type=int, default=10, help="DDIM steps (default 10)")
    gen.add_argument("--seed", type=int, default=0, help="base seed (sequence i uses seed + i)")
    gen.add_argument("--out", default=None, help="write results JSON and Markdown here")
    gen.set_defaults(func=_generation)
    plaus = commands.add_parser(
        "plausibility", help="how often default `genhoi generate` passes its MuJoCo check (splits + held-out set)",
        description="Run default `genhoi generate` (DDIM-50 + guidance, finishing, best of "
                    "--candidates) on the first --count (text, object) pairs of the unseen and cross-dataset "
                    "test splits (built into --data-dir if absent) and on the developers' held-out set (trimesh "
                    "primitives and pybullet_data meshes in no split, 0.2-0.8 m, written to --data-dir/heldout, "
                    "prompts of every interaction type). Reports the fraction passing the MuJoCo check, the "
                    "failure reasons, whether the result does what the prompt asks (the rule of its interaction "
                    "type), keyframe seams, bone-length range and untouched-motion frames. Writes "
                    "OUT/plausibility.md and OUT/plausibility.json. About 5-10 s per result on 2 CPU cores.")
    plaus.add_argument("--out", required=True, metavar="DIR", help="write plausibility.md/.json here")
    plaus.add_argument("--data-dir", default=None, metavar="DIR", help="test splits and held-out meshes "
                       "(default: OUT/data)")
    plaus.add_argument("--count", type=int, default=24, metavar="N", help="results per split (default 24)")
    plaus.add_argument("--per-object", type=int, default=3, metavar="N",
                       help="interaction types per held-out object (default 3: 48 results)")
    plaus.add_argument("--sets", default="unseen,cross_dataset,heldout",
                       help="comma-separated sets among seen, unseen, cross_dataset, heldout")
    plaus.add_argument("--candidates", type=int, default=4, metavar="N", help="best-of-N (default 4)")
    plaus.add_argument("--weights", default=None, metavar="DIR", help="weights dir (default: the shipped weights)")
    plaus.add_argument("--motion-source", default=None, choices=("prior", "retrieval"),
                       help="where the human motion comes from (default: genhoi generate's default)")
    plaus.add_argument("--seed", type=int, default=0, help="base seed: result i uses seed + i (default 0)")
    plaus.add_argument("--interaction", default=None, metavar="TYPE",
                       help="one interaction type only, e.g. tip_over (which random draws, and so the built "
                            "splits, leave out): each split's --count sequences are made by the generator for "
                            "TYPE on that split's objects, and every held-out object gets TYPE's prompt")
    plaus.set_defaults(func=_plausibility)


def _tables(args) -> int:
    import dataclasses
    import shlex
    import sys

    import torch

    from genhoi_core.errors import GenHOIError
    from genhoi_core.evaluation.tables import EvalPlan, run_tables, tables_markdown, write_report

    if not args.out:
        raise GenHOIError("genhoi eval needs --out DIR (or a subcommand: anchornet, generation)")
    torch.manual_seed(args.seed)
    plan = EvalPlan.quick() if args.quick else EvalPlan()
    plan = dataclasses.replace(plan, seed=args.seed, candidates=args.candidates, finishing=not args.no_finishing,
                               interactions=tuple(k.strip() for k in args.interactions.split(",") if k.strip()),
                               **({"num_sequences": args.num_sequences} if args.num_sequences is not None else {}))
    data_dir = Path(args.data_dir) if args.data_dir else Path(args.out) / "data"
    report = run_tables(plan, data_dir=data_dir, weights_dir=args.weights, ablation_dir=args.ablation_weights,
                        progress=not args.no_progress)
    command = shlex.join(["genhoi", "eval", *sys.argv[2:]]) if sys.argv[1:2] == ["eval"] else "genhoi eval"
    json_path, md_path = write_report(report, args.out, command=command)
    print(tables_markdown(report, command=command))
    print(f"wrote {md_path} and {json_path}")
    return 0


def _parse_splits(items: list[str]) -> dict[str, str]:
    from genhoi_core.errors import GenHOIError

    splits = {}
    for item in items:
        if "=" not in item:
            raise GenHOIError(f"--split must be NAME=DIR, got {item!r}")
        name, path = item.split("=", 1)
        splits[name] = path
    return splits


def _anchornet(args) -> int:
    import torch

    from genhoi_core.data.dataset import AnchorFrameDataset
    from genhoi_core.data.store import HOIStore
    from genhoi_core.evaluation.anchornet import NearestNeighbourBaseline, evaluate_keyframes, keyframe_dataset
    from genhoi_core.pipeline import DEFAULT_WEIGHTS_DIR
    from genhoi_core.models.loading import load_model
    from genhoi_core.training.loop import load_text_embeddings

    torch.manual_seed(0)
    model, config, _ = load_model(args.weights or DEFAULT_WEIGHTS_DIR / "anchornet_small", kind="anchornet")
    train = HOIStore(args.train)
    indices = range(min(args.retrieval_sequences, len(train)))
    train_texts = [t for i in indices for t in train.records[i].texts]
    train_view = AnchorFrameDataset(train, indices=indices,
                                    text_embeddings=load_text_embeddings(args.train, train_texts,
                                                                         encoder=config.text_encoder))
    baseline = NearestNeighbourBaseline(train_view)
    results = {}
    for name, path in _parse_splits(args.split).items():
        store = HOIStore(path)
        count = min(args.max_sequences, len(store))
        emb = load_text_embeddings(path, [t for i in range(count) for t in store.records[i].texts],
                                   encoder=config.text_encoder)
        test = keyframe_dataset(store, emb)
        test.samples = [(s, t) for s, t in test.samples if s < count]
        results[name] = evaluate_keyframes(model, test, baseline=baseline)
        results[name]["num_sequences"] = count
    table = anchornet_markdown(results)
    print(table)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "anchornet.json", json.dumps(results, indent=2))
        atomic_write_text(out / "anchornet.md", table)
    return 0


_COLUMNS = (("center_error_cm", "centre err (cm)"), ("orientation_error_deg", "orient. err (deg)"),
            ("o_obj", "O_obj"), ("chamfer_cm", "Chamfer (cm)"),
            ("contact_hand_distance_cm", "hand-surface dist @contact (cm)"),
            ("contact_p_hand_cm", "P_hand @contact (cm)"))


def anchornet_markdown(results: dict) -> str:
    lines = []
    for split, methods in results.items():
        lines.append(f"\n**{split}** ({methods['num_sequences']} sequences, "
                     f"{methods['anchornet']['num_keyframes']} keyframes)\n")
        lines.append("| method | " + " | ".join(label for _, label in _COLUMNS) + " |")
        lines.append("|---|" + "---|" * len(_COLUMNS))
        for method, values in methods.items():
            if method == "num_sequences":
                continue
            lines.append(f"| {method} | " + " | ".join(f"{values.get(key, float('nan')):.2f}" for key, _ in _COLUMNS)
                         + " |")
    return "\n".join(lines) + "\n"


_GEN_COLUMNS = (("contact_precision", "C_prec"), ("contact_recall", "C_rec"), ("contact_f1", "F1"),
                ("contact_fraction", "C%"), ("p_hand_cm", "P_hand (cm)"), ("foot_sliding_cm", "FS (cm)"),
                ("mpjpe_cm", "MPJPE (cm)"), ("t_root_cm", "T_root (cm)"), ("t_obj_cm", "T_obj (cm)"),
                ("o_obj", "O_obj"))


def generation_markdown(results: dict) -> str:
    lines = []
    for split, methods in results.items():
        count = next(iter(methods.values()))["num_sequences"]
        lines.append(f"\n**{split}** ({count} sequences)\n")
        lines.append("| method | " + " | ".join(label for _, label in _GEN_COLUMNS) + " |")
        lines.append("|---|" + "---|" * len(_GEN_COLUMNS))
        for method, agg in methods.items():
            lines.append(f"| {method} | " + " | ".join(f"{agg['mean'].get(key, float('nan')):.3g}"
                                                       for key, _ in _GEN_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def _generation(args) -> int:
    import sys

    import torch

    from genhoi_core.data.store import HOIStore
    from genhoi_core.evaluation.generation import evaluate_generation
    from genhoi_core.pipeline import GenHOIPipeline

    torch.manual_seed(args.seed)
    pipeline = GenHOIPipeline.from_pretrained(args.weights)
    results = {}
    for name, path in _parse_splits(args.split).items():
        store = HOIStore(path)
        sequences = [store.sequence(i) for i in range(min(args.max_sequences, len(store)))]
        results[name] = evaluate_generation(
            pipeline, sequences, steps=args.steps, seed=args.seed,
            progress=lambda done, total: print(f"{name}: {done}/{total}", file=sys.stderr))
    table = generation_markdown(results)
    print(table)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "generation.json", json.dumps(results, indent=2, default=float))
        atomic_write_text(out / "generation.md", table)
    return 0


def _plausibility(args) -> int:
    import shlex
    import sys

    from genhoi_core.data.store import HOIStore
    from genhoi_core.evaluation import plausibility as plaus
    from genhoi_core.evaluation.tables import TEST_SPLITS, ensure_split
    from genhoi_core.pipeline import GenHOIPipeline

    out = Path(args.out)
    data_dir = Path(args.data_dir) if args.data_dir else out / "data"
    wanted = [name.strip() for name in args.sets.split(",") if name.strip()]
    splits = {s.name: s for s in TEST_SPLITS}
    unknown = [n for n in wanted if n not in splits and n != "heldout"]
    if unknown:
        from genhoi_core.errors import GenHOIError

        raise GenHOIError(f"unknown set(s) {unknown}; valid sets are {', '.join([*splits, 'heldout'])}")
    if args.interaction is not None:
        from genhoi_core.data.types import get_type

        get_type(args.interaction)  # an unknown name fails here, with the valid ones
    items = []
    for name in wanted:
        if name == "heldout":
            items += plaus.heldout_plausibility_items(data_dir / "heldout", per_object=args.per_object,
                                                      seed=args.seed, interaction=args.interaction)
        elif args.interaction is not None:
            items += plaus.generated_items(name, splits[name], args.interaction, args.count, seed=args.seed)
        else:
            store = HOIStore(ensure_split(data_dir, splits[name], max(args.count, 2)))
            items += plaus.split_items(name, store, args.count, seed=args.seed)
    pipeline = GenHOIPipeline.from_pretrained(args.weights)

    def progress(done, total, row):
        print(f"[{done}/{total}] {row['set']} {row['object']} {row['kind']}: "
              f"{'plausible' if row['plausible'] else 'implausible'} ({row['wall_s']:.1f} s)", flush=True)

    report = plaus.run(pipeline, items, candidates=args.candidates, progress=progress,
                       motion_source=args.motion_source)
    command = "genhoi " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "plausibility.json", json.dumps({**report, "command": command}, indent=2))
    text = plaus.markdown(report, command=command)
    atomic_write_text(out / "plausibility.md", text)
    print(text)
    return 0
