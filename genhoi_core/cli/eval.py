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
    plan = dataclasses.replace(plan, seed=args.seed, **({"num_sequences": args.num_sequences}
                                                       if args.num_sequences is not None else {}))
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
