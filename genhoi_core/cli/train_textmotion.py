"""``genhoi train textmotion``: the text-motion feature extractor behind FID and R-precision.

    genhoi train textmotion --data data/train --out runs/textmotion_small --steps 3000 --threads 1

``add_parser`` takes the NETWORK sub-parsers of ``genhoi train``;
``python -m genhoi_core.cli.train_textmotion --data ...`` runs it on its own.
"""

from __future__ import annotations

import argparse
import logging
import sys
import textwrap
from pathlib import Path

from genhoi_core.cli.train import (_load_config_file, _non_negative_float, _non_negative_int, _positive_float,
                                   _positive_int, command_line)
from genhoi_core.errors import GenHOIError

KIND = "textmotion"
_DESCRIPTION = (
    "Train the text-motion feature extractor of the FID and R-precision metrics (Guo et al. 2022): a motion encoder "
    "(1D convolutions + GRU over the human's joint positions, invariant to the start position and heading) and "
    "a text encoder (MLP over the cached MiniLM sentence embedding), trained with a symmetric InfoNCE loss so "
    "that a motion and its description embed close together (L2-normalised, cosine similarity). Evaluate with "
    "genhoi_core.evaluation.text_motion.motion_metrics; see docs/evaluation.md.")
_EPILOG = """\
Outputs (in --out): model.safetensors (both encoders + the motion-feature mean/std),
config.json (kind "text_motion": architecture, data, final loss and batch top-1
accuracy, command), optimizer.safetensors + trainer.json (for --resume), log.jsonl.
The shipped extractor is genhoi_core/weights/textmotion_small (model.safetensors +
config.json copied from --out).
"""


def add_parser(kinds) -> None:
    """Register ``textmotion`` with the NETWORK sub-parsers of ``genhoi train``."""
    _add_arguments(kinds.add_parser(KIND, help="the text-motion feature extractor (FID / R-precision)",
                                    description=textwrap.fill(_DESCRIPTION, 80), epilog=_EPILOG,
                                    formatter_class=argparse.RawDescriptionHelpFormatter))


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, metavar="DIR",
                   help="dataset directory written by `genhoi data build` (required)")
    p.add_argument("--config", default="small", metavar="small|FILE.json",
                   help="architecture: 'small' or a JSON TextMotionConfig (or a checkpoint's config.json) "
                        "(default: small)")
    p.add_argument("--out", default=None, metavar="DIR", help="checkpoint directory (default: runs/textmotion_<config>)")
    p.add_argument("--steps", type=_non_negative_int, default=3000, metavar="N",
                   help="total optimiser steps, including those of a resumed run (default: 3000)")
    p.add_argument("--batch-size", type=_positive_int, default=128, metavar="B",
                   help="sequences per step; each one's negatives are the rest of the batch (default: 128)")
    p.add_argument("--lr", type=_positive_float, default=1e-3, metavar="LR",
                   help="AdamW learning rate, constant (default: 0.001)")
    p.add_argument("--weight-decay", type=_non_negative_float, default=0.0, metavar="W",
                   help="AdamW decoupled weight decay (default: 0)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the initial weights, data order, paraphrase choice and dropout (default: 0)")
    p.add_argument("--resume", action="store_true",
                   help="continue the checkpoint in --out from its saved step")
    p.add_argument("--max-minutes", type=_non_negative_float, default=None, metavar="M",
                   help="wall-clock budget in minutes: stop, save and exit 0 when spent (default: no limit)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="compute device (default: cpu)")
    p.add_argument("--log-every", type=_positive_int, default=50, metavar="N",
                   help="steps between lines of OUT/log.jsonl (default: 50)")
    p.add_argument("--save-every", type=_positive_int, default=1000, metavar="N",
                   help="steps between checkpoints; one is always written at the end (default: 1000)")
    p.add_argument("--threads", type=_positive_int, default=None, metavar="N",
                   help="torch CPU threads (default: torch's choice)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (log lines only)")
    p.set_defaults(func=run, kind=KIND)


def run(args) -> int:
    import torch

    from genhoi_core.models.text_motion import TextMotionConfig
    from genhoi_core.training.text_motion import train_text_motion

    if args.threads:
        torch.set_num_threads(args.threads)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s: %(message)s",
                        stream=sys.stderr)
    if args.config == "small":
        config, name = TextMotionConfig.small(), "small"
    elif Path(args.config).is_file():
        config, name = _load_config_file(Path(args.config), TextMotionConfig), Path(args.config).stem
    else:
        raise GenHOIError(f"--config must be 'small' or an existing JSON file, got {args.config!r}")
    out = Path(args.out) if args.out else Path("runs") / f"{KIND}_{name}"
    result = train_text_motion(args.data, out, config=config, steps=args.steps, batch_size=args.batch_size,
                               lr=args.lr, seed=args.seed, resume=args.resume, progress=not args.no_progress,
                               log_every=args.log_every, save_every=args.save_every, max_minutes=args.max_minutes,
                               device=args.device, weight_decay=args.weight_decay,
                               command_line=command_line(args, out))
    losses = ", ".join(f"{k} {v:.4g}" for k, v in result.final_losses.items()) or "no steps run"
    print(f"genhoi train {KIND}: {result.stopped} at step {result.step}/{args.steps} "
          f"({result.wall_time_s:.1f} s total; {losses}); checkpoint: {result.out_dir}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m genhoi_core.cli.train_textmotion``: this subcommand without the rest of ``genhoi``."""
    parser = argparse.ArgumentParser(prog="python -m genhoi_core.cli.train_textmotion", description=textwrap.fill(_DESCRIPTION, 80),
                                     epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except GenHOIError as err:
        print(f"genhoi train {KIND}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
