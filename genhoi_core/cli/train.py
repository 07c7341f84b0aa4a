"""``genhoi train {anchornet,contactdm,prior}``: train the networks on a built dataset.

    genhoi train anchornet --data data/ --config small
    genhoi train contactdm --data data/ --config small --variant k3 --max-minutes 60
    genhoi train prior --data data/ --config small --resume
    torchrun --nproc_per_node=2 -m genhoi_core.cli train contactdm --data data/ --config small

Checkpoints are safetensors directories (see docs/training.md); ``--resume``
continues one from its saved step.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shlex
import sys
import textwrap
from pathlib import Path

from genhoi_core.errors import GenHOIError

_PRESETS = ("small", "paper")
_VARIANT_HELP = {
    "full": "the full contact-aware model (default)",
    "wo_ca": "without the Contact-Aware encoder/attention and keyframe poses (text + object only)",
    "wo_ca_keyframes": "the paper's w/o CA: no Contact-Aware encoder/attention, with the keyframe poses",
    "uniform": "uniform instead of KNN human-point sampling in the contact encoder",
    "additive": "additive fusion of the keyframe features instead of cross-attention",
    "k1": "K = 1 keyframe", "k3": "K = 3 keyframes", "k8": "K = 8 keyframes",
}
_DEFAULTS = {  # kind: (steps, batch size, learning rate)
    "anchornet": (20000, 16, 3e-4),
    "contactdm": (20000, 16, 1e-4),
    "prior": (20000, 16, 1e-4),
}

_EPILOG = """\
Outputs (in --out): model.safetensors (weights, and for diffusion models the EMA
weights + feature normaliser), config.json (architecture, data, losses, command),
optimizer.safetensors + trainer.json (for --resume), log.jsonl (losses every
--log-every steps). No pickle files are ever written or read.

Text embeddings are cached in DATA/text_embeddings_<encoder>.safetensors.
Distributed: launch with `torchrun --nproc_per_node=N -m genhoi_core.cli train ...`
(gloo on CPU, nccl with --device cuda); --batch-size is per process and only
rank 0 writes files.
"""


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _non_negative_float(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _unit_float(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def add_parser(subparsers) -> None:
    train = subparsers.add_parser(
        "train", help="train AnchorNet, ContactDM, the motion prior or the text-motion extractor",
        description="Train one of the GenHOI networks on a dataset built with `genhoi data build`.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    kinds = train.add_subparsers(dest="kind", metavar="NETWORK")
    kinds.required = True
    descriptions = {
        "anchornet": "Object-AnchorNet (stage 1): object pose at a human keyframe, trained on single "
                     "frames (10 fps). Object Pop-up loss, AdamW.",
        "contactdm": "ContactDM (stage 2): contact-aware diffusion over 120-frame windows. x0 prediction, "
                     "L1, cosine schedule T=1000, EMA 0.995, AdamW.",
        "prior": "the text-conditioned human-motion prior: ContactDM without contact awareness "
                 "(text + object only), saved as kind 'prior'.",
    }
    for kind, text in descriptions.items():
        steps, batch, lr = _DEFAULTS[kind]
        p = kinds.add_parser(kind, help=text.split(":")[0], description=textwrap.fill(text, 80), epilog=_EPILOG,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("--data", required=True, metavar="DIR",
                       help="dataset directory written by `genhoi data build` (required)")
        p.add_argument("--config", default="small", metavar="small|paper|FILE.json",
                       help="architecture preset: 'small' (CPU-trainable) or 'paper' (the paper's sizes), or a "
                            "JSON file of the model config (or a checkpoint's config.json) (default: small)")
        if kind == "contactdm":
            p.add_argument("--variant", default="full", choices=tuple(_VARIANT_HELP),
                           help="paper ablation applied on top of --config: "
                                + "; ".join(f"{k} = {v}" for k, v in _VARIANT_HELP.items()))
        p.add_argument("--out", default=None, metavar="DIR",
                       help=f"checkpoint directory (default: runs/{kind}_<config>"
                            + ("[_<variant>]" if kind == "contactdm" else "") + ")")
        p.add_argument("--steps", type=_non_negative_int, default=steps, metavar="N",
                       help=f"total optimiser steps, including those of a resumed run (default: {steps})")
        p.add_argument("--batch-size", type=_positive_int, default=batch, metavar="B",
                       help=f"samples per step and per process (default: {batch}; "
                            + ("frames" if kind == "anchornet" else "120-frame windows") + ")")
        p.add_argument("--lr", type=_positive_float, default=lr, metavar="LR",
                       help=f"AdamW learning rate, constant (default: {lr:g})")
        p.add_argument("--weight-decay", type=_non_negative_float, default=0.0, metavar="W",
                       help="AdamW decoupled weight decay (default: 0)")
        p.add_argument("--seed", type=int, default=0, metavar="S",
                       help="seed of the initial weights, data order, noise and dropout (default: 0)")
        p.add_argument("--resume", action="store_true",
                       help="continue the checkpoint in --out from its saved step (optimizer, EMA and data "
                            "order included); without it an existing checkpoint is never overwritten")
        p.add_argument("--init", default=None, metavar="DIR",
                       help="fine-tune from this checkpoint (same kind and network config; loss weights may "
                            "differ; e.g. the shipped "
                            "genhoi_core/weights/contactdm_small); ignored with --resume (default: random init)")
        p.add_argument("--max-minutes", type=_non_negative_float, default=None, metavar="M",
                       help="wall-clock budget of this run in minutes: stop, save and exit 0 when it is spent "
                            "(continue later with --resume) (default: no limit)")
        p.add_argument("--device", default="cpu", choices=("cpu", "cuda"),
                       help="compute device; under torchrun 'cuda' uses GPU LOCAL_RANK (default: cpu)")
        if kind != "anchornet":
            p.add_argument("--object-loss-weight", type=_positive_float, default=None, metavar="W",
                           help="L1 weight of the 9 object channels relative to the 208 human/contact channels "
                                "(default: training.contactdm.OBJECT_LOSS_WEIGHT = 10; 1 is the plain CHOIS mean)")
            p.add_argument("--ema-decay", type=_unit_float, default=0.995, metavar="D",
                           help="EMA decay of the inference weights, per EMA update (every 10 steps) "
                                "(default: 0.995)")
        else:
            p.add_argument("--contact-only", action="store_true",
                           help="train only on frames where a hand touches the object (default: all frames)")
        p.add_argument("--log-every", type=_positive_int, default=50, metavar="N",
                       help="steps between lines of OUT/log.jsonl (default: 50)")
        p.add_argument("--save-every", type=_positive_int, default=1000, metavar="N",
                       help="steps between checkpoints; one is always written at the end (default: 1000)")
        p.add_argument("--workers", type=_non_negative_int, default=0, metavar="N",
                       help="DataLoader worker processes; 0 loads in the training process, which keeps resumed "
                            "runs bitwise reproducible (default: 0)")
        p.add_argument("--threads", type=_positive_int, default=None, metavar="N",
                       help="torch CPU threads per process (default: torch's choice; torchrun sets 1)")
        p.add_argument("--no-progress", action="store_true", help="no progress bar (log lines only)")
        p.set_defaults(func=run, kind=kind)
    from genhoi_core.cli import train_textmotion  # the FID / R-precision feature extractor

    train_textmotion.add_parser(kinds)


# --------------------------------------------------------------------------- config resolution

def _load_config_file(path: Path, config_cls):
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise GenHOIError(f"--config {path}: cannot read a JSON model config: {err}") from None
    if isinstance(data, dict) and "config" in data and "kind" in data:  # a checkpoint's config.json
        data = data["config"]
    try:
        return config_cls.from_json(json.dumps(data))  # checks field names and types
    except (TypeError, GenHOIError) as err:
        raise GenHOIError(f"--config {path} is not a valid {config_cls.__name__}: {err}") from None


def resolve_config(kind: str, spec: str, variant: str = "full"):
    """(config, name) for --config/--variant; name is used in the default output directory."""
    if kind == "anchornet":
        from genhoi_core.models.anchornet import AnchorNetConfig as cls
    else:
        from genhoi_core.models.contactdm import ContactDMConfig as cls
    if spec in _PRESETS:
        config, name = getattr(cls, spec)(), spec
    else:
        path = Path(spec)
        if not path.is_file():
            raise GenHOIError(f"--config must be one of {', '.join(_PRESETS)} or an existing JSON file, got {spec!r}")
        config, name = _load_config_file(path, cls), path.stem
    if kind == "contactdm":
        from genhoi_core.training.contactdm import apply_variant

        config = apply_variant(config, variant)
        if variant != "full":
            name = f"{name}_{variant}"
    elif kind == "prior":
        config = dataclasses.replace(config, contact_aware=False, keyframe_poses=False)
    return config, name


def command_line(args, out: Path) -> str:
    """The effective command (every option spelled out, defaults included), for config.json."""
    words = ["genhoi", "train", args.kind]
    skip = {"func", "kind", "command", "out"}
    for key, value in sorted(vars(args).items()):
        if key in skip or value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        words += [flag] if value is True else [flag, str(value)]
    return shlex.join([*words, "--out", str(out)])


def run(args) -> int:
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s: %(message)s",
                        stream=sys.stderr)
    config, name = resolve_config(args.kind, args.config, getattr(args, "variant", "full"))
    out = Path(args.out) if args.out else Path("runs") / f"{args.kind}_{name}"
    common = dict(steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed, resume=args.resume,
                  progress=not args.no_progress, log_every=args.log_every, save_every=args.save_every,
                  max_minutes=args.max_minutes, device=args.device, weight_decay=args.weight_decay,
                  num_workers=args.workers, command_line=command_line(args, out), init_from=args.init)
    if args.kind == "anchornet":
        from genhoi_core.training.anchornet import train_anchornet

        result = train_anchornet(args.data, out, config=config, contact_only=args.contact_only, **common)
    else:
        from genhoi_core.training.contactdm import OBJECT_LOSS_WEIGHT, train_contactdm

        weight = OBJECT_LOSS_WEIGHT if args.object_loss_weight is None else args.object_loss_weight
        result = train_contactdm(args.data, out, config=config, ema_decay=args.ema_decay, kind=args.kind,
                                 object_loss_weight=weight, **common)
    import os

    if int(os.environ.get("RANK", "0")) == 0:
        losses = ", ".join(f"{k} {v:.4g}" for k, v in result.final_losses.items()) or "no steps run"
        print(f"genhoi train {args.kind}: {result.stopped} at step {result.step}/{args.steps} "
              f"({result.wall_time_s:.1f} s total; {losses}); checkpoint: {result.out_dir}")
    return 0
