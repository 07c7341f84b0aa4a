"""``genhoi generate``: the main job, text + mesh -> sequence, MCAP, picture, report."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from genhoi_core.errors import FileFormatError


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "generate", help="generate a 4D human-object interaction from text and an object mesh",
        description="Generate a human motion, an object trajectory and contact labels for TEXT and the "
                    "object mesh, with the shipped weights, then check it in MuJoCo. Writes "
                    "sequence.npz, session.mcap (ROS 2 JointState/PoseStamped/MarkerArray for Foxglove or "
                    "`ros2 bag`), animation.gif and summary.json into --out.")
    parser.add_argument("text", help='the command, e.g. "lift the box and put it down"')
    parser.add_argument("--object", required=True, metavar="MESH",
                        help="object mesh file (obj/stl/ply/glb/off) in metres")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    parser.add_argument("--seed", type=int, default=0, help="random seed; equal inputs and seed give equal output")
    parser.add_argument("--frames", type=int, default=120, help="frames at 30 fps (default 120 = 4 s)")
    parser.add_argument("--sampler", choices=("ddim", "ddpm"), default="ddim",
                        help="ddim (default, --steps steps) or ddpm (1000 steps, as CHOIS samples)")
    parser.add_argument("--steps", type=int, default=50, help="DDIM denoising steps (default 50)")
    parser.add_argument("--no-guidance", action="store_true", help="switch off reconstruction guidance")
    parser.add_argument("--motion", metavar="FILE",
                        help="human motion to follow: a genhoi sequence .npz or an AMASS-style .npz")
    parser.add_argument("--motion-source", choices=("prior", "retrieval"), default="prior",
                        help="where the motion comes from without --motion (default: the trained prior)")
    parser.add_argument("--weights", metavar="DIR", help="weights directory (default: the shipped weights)")
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    parser.add_argument("--no-video", action="store_true", help="skip the GIF")
    parser.add_argument("--no-sim", action="store_true", help="skip the MuJoCo plausibility check")
    parser.set_defaults(func=run)


class _StageProgress:
    """One progress bar per pipeline stage (motion prior, keyframes, diffusion...)."""

    def __init__(self, tqdm):
        self._tqdm = tqdm
        self._bar = None
        self._stage = None

    def __call__(self, stage: str, step: int, total: int) -> None:
        if stage != self._stage or self._bar is None:
            self.close()
            self._stage = stage
            self._bar = self._tqdm(total=max(total, 1), desc=stage, unit="step", file=sys.stderr, leave=False)
        self._bar.n = min(step + 1, self._bar.total)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _load_motion(path: str):
    from genhoi_core.sequence import HOISequence

    try:
        return HOISequence.load_npz(path)
    except FileFormatError:
        from genhoi_core.data.loaders import load_amass

        return load_amass(path)


def _prepare_out(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".genhoi_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise FileFormatError(f"cannot write to output directory {out}: {err.strerror or err}") from None


def run(args) -> int:
    from tqdm import tqdm

    from genhoi_core.geometry.mesh import ObjectMesh
    from genhoi_core.metrics import evaluate_sequence
    from genhoi_core.models.guidance import GuidanceConfig
    from genhoi_core.pipeline import GenHOIPipeline, SamplerOptions

    out = Path(args.out)
    _prepare_out(out)
    mesh = ObjectMesh.load(args.object)
    sampler = SamplerOptions(name=args.sampler, steps=args.steps,
                             guidance=GuidanceConfig(enabled=not args.no_guidance))
    motion = _load_motion(args.motion) if args.motion else None
    started = time.perf_counter()
    pipeline = GenHOIPipeline.from_pretrained(args.weights, device=args.device)
    load_s = time.perf_counter() - started
    progress = _StageProgress(tqdm)
    result = pipeline.generate(args.text, mesh, motion=motion, motion_source=args.motion_source,
                               num_frames=args.frames, seed=args.seed, sampler=sampler, callback=progress)
    progress.close()
    seq = result.sequence
    seq.object_mesh_uri = str(Path(args.object).resolve())
    paths = {"sequence": str(seq.save_npz(out / "sequence.npz"))}
    from genhoi_core.export.mcap_writer import write_mcap

    paths["mcap"] = str(write_mcap(seq, out / "session.mcap"))
    if not args.no_video:
        from genhoi_core.export.render import render_gif

        paths["animation"] = str(render_gif(seq, out / "animation.gif"))
    summary = {"text": seq.text, "object": args.object, "frames": seq.num_frames, "fps": seq.fps,
               "seed": args.seed, "sampler": args.sampler, "steps": args.steps if args.sampler == "ddim" else 1000,
               "guidance": not args.no_guidance, "motion_source": result.motion_source,
               "keyframes": result.keyframes, "weights_load_s": round(load_s, 3),
               "timings_s": {k: round(v, 3) for k, v in result.timings_s.items()},
               "geometric_metrics": evaluate_sequence(seq), "files": paths}
    if not args.no_sim:
        from genhoi_core.simulation import check_plausibility

        summary["plausibility"] = check_plausibility(seq).to_dict()
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    _print_summary(summary)
    return 0


def _print_summary(summary: dict) -> None:
    print(f"text: {summary['text']!r}  frames: {summary['frames']} @ {summary['fps']:g} fps  "
          f"motion: {summary['motion_source']}  generation: {summary['timings_s']['total']:.2f} s")
    for key, value in summary["geometric_metrics"].items():
        print(f"  {key:28s} {value:.4g}" if isinstance(value, float) else f"  {key:28s} {value}")
    report = summary.get("plausibility")
    if report:
        print(f"MuJoCo plausibility: {report['verdict']}")
        for reason in report.get("reasons", []):
            print(f"  - {reason}")
    for name, path in summary["files"].items():
        print(f"{name:10s} {path}")
