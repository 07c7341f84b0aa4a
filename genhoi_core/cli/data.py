"""``genhoi data``: build the procedural dataset and render sequences."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("data", help="build synthetic HOI datasets and render sequences")
    commands = parser.add_subparsers(dest="data_command", metavar="SUBCOMMAND", required=True)
    build = commands.add_parser(
        "build", help="generate a deterministic procedural HOI dataset",
        description="Generate NUM 120-frame, 30 fps HOI sequences of SPLIT with the procedural generator, "
                    "in parallel, deterministically for SEED, into OUT (format: docs/data.md).")
    build.add_argument("--out", required=True, metavar="DIR", help="output directory")
    build.add_argument("--num", type=int, required=True, help="number of sequences")
    build.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    build.add_argument("--split", choices=("seen", "unseen", "cross_dataset"), default="seen",
                       help="object split (default seen)")
    build.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    build.add_argument("--static-poses", type=_non_negative, default=0, metavar="N",
                       help="also write N static single-frame 3D HOI poses (holds, crouches, push poses, "
                            "no-contact negatives) for stage 1; `genhoi train anchornet` uses them with the "
                            "10 fps frames (default 0: none)")
    build.add_argument("--interactions", type=_type_names, default=None, metavar="NAMES",
                       help="comma-separated interaction types each sequence's random draw picks from, or "
                            "'all' for every registered type (default: the training types, without "
                            "place_at_height and tip_over, as every shipped split was built)")
    build.set_defaults(func=_build)
    show = commands.add_parser("show", help="render a sequence (.npz) to an animated GIF",
                               description="Render body and object of a sequence file to a GIF.")
    show.add_argument("file", help="sequence .npz (genhoi format)")
    show.add_argument("--out", required=True, help="output .gif path")
    show.add_argument("--stride", type=int, default=2, help="render every STRIDE-th frame (default 2)")
    show.set_defaults(func=_show)


def _non_negative(value: str) -> int:
    number = int(value)
    if number < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {number}")
    return number


def _type_names(value: str) -> tuple[str, ...]:
    from genhoi_core.data.generator import checked_draw_from
    from genhoi_core.data.types import INTERACTIONS
    from genhoi_core.errors import GenHOIError

    names = INTERACTIONS if value.strip() == "all" else tuple(n.strip() for n in value.split(",") if n.strip())
    try:
        return checked_draw_from(names)
    except GenHOIError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _build(args) -> int:
    from genhoi_core.data.build import build_dataset

    manifest = build_dataset(args.out, num=args.num, seed=args.seed, split=args.split, workers=args.workers,
                             static_poses=args.static_poses, interactions=args.interactions)
    rate = manifest["num_sequences"] / max(manifest["build_seconds"], 1e-9)
    print(json.dumps(manifest, indent=2))
    if manifest["num_static_poses"]:  # the rate would mix sequences and (much cheaper) static poses
        print(f"{manifest['num_sequences']} sequences + {manifest['num_static_poses']} static poses in "
              f"{manifest['build_seconds']:.1f} s ({manifest['workers']} workers)")
    else:
        print(f"{manifest['num_sequences']} sequences in {manifest['build_seconds']:.1f} s "
              f"({rate:.1f} seq/s, {manifest['workers']} workers)")
    return 0


def _show(args) -> int:
    from genhoi_core.export.render import render_gif
    from genhoi_core.sequence import HOISequence

    path = render_gif(HOISequence.load_npz(args.file), Path(args.out), stride=args.stride)
    print(path)
    return 0
