"""``genhoi eval``: measured numbers, each from one rerunnable command."""

from __future__ import annotations

import json
from pathlib import Path

_SPLIT_HELP = "held-out dataset dirs as NAME=DIR (e.g. unseen=data/test_unseen); repeatable"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("eval", help="evaluate the networks on held-out synthetic splits")
    commands = parser.add_subparsers(dest="eval_command", metavar="SUBCOMMAND", required=True)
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
    from genhoi_core.training.checkpoint import load_model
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
        (out / "anchornet.json").write_text(json.dumps(results, indent=2))
        (out / "anchornet.md").write_text(table)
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
