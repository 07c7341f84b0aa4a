"""``genhoi sim``: MuJoCo physical plausibility check of a generated sequence.

    genhoi sim check SEQ.npz [--json OUT] [--video OUT.gif|.mp4] [--no-dynamic] [--density KG_M3]

Prints the report. Exit status: 0 plausible, 1 implausible, 2 bad input (the
dispatcher turns GenHOIError into status 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

_DESCRIPTION = """\
Replay an HOI sequence (.npz written by HOISequence.save_npz, with its object mesh)
in MuJoCo and report its physical plausibility: human-object penetration, floor
penetration, floating object, contact-label agreement, foot sliding, and (unless
--no-dynamic) whether the object, simulated as a free rigid body under gravity,
follows its generated trajectory. Exit status 0 plausible, 1 implausible, 2 error.
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sim`` (with subcommand ``check``) on an argparse subparsers object."""
    from genhoi_core.simulation.defaults import DEFAULT_DENSITY_KG_M3  # light: no MuJoCo/torch import

    parser = subparsers.add_parser("sim", help="MuJoCo physical plausibility check", description=_DESCRIPTION,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    check = sub.add_parser("check", help="check one sequence file", description=_DESCRIPTION,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    check.add_argument("sequence", metavar="SEQ.npz", type=Path, help="sequence file (HOISequence.save_npz)")
    check.add_argument("--json", metavar="OUT", type=Path, help="also write the report as JSON (NaN as null)")
    check.add_argument("--video", metavar="OUT.mp4|.gif", type=Path,
                       help="also write a video (MuJoCo offscreen render, else a matplotlib plot)")
    check.add_argument("--no-dynamic", action="store_true",
                       help="skip the dynamic check (free object under gravity); kinematic checks only")
    check.add_argument("--density", metavar="KG_M3", type=float, default=DEFAULT_DENSITY_KG_M3,
                       help=f"object density for its mass, kg/m^3 (default {DEFAULT_DENSITY_KG_M3:g})")
    check.set_defaults(func=run_check)
    parser.set_defaults(func=lambda args: (parser.print_help(), 1)[1])
    return parser


def run_check(args) -> int:
    from genhoi_core.sequence import HOISequence
    from genhoi_core.simulation import SimSettings, check_plausibility_with_trace

    if args.video is not None:
        from genhoi_core.simulation.render import _check_writer

        _check_writer(Path(args.video))  # fail before the simulation, not after
    seq = HOISequence.load_npz(args.sequence)
    settings = SimSettings(density_kg_m3=args.density)
    report, trace = check_plausibility_with_trace(seq, dynamic=not args.no_dynamic, settings=settings)
    print(f"{args.sequence}: {seq.num_frames} frames at {seq.fps:g} Hz, text {seq.text!r}")
    print(report.summary())
    if args.json is not None:
        from genhoi_core.fileio import atomic_write_text

        atomic_write_text(args.json, report.to_json(indent=2) + "\n")  # OutputError (exit 2) when it cannot
        print(f"report written to {args.json}")
    if args.video is not None:
        from genhoi_core.fileio import atomic_path
        from genhoi_core.simulation.render import render_video

        with atomic_path(args.video) as private:  # the renderer opens the file by name: give it a private one
            backend = render_video(seq, private, trace=trace)
        print(f"video written to {args.video} ({backend})")
    return 0 if report.plausible else 1
