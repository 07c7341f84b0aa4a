"""``genhoi generate``: the main job, text + mesh -> sequence, MCAP, picture, report."""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
import time
from pathlib import Path

from genhoi_core.errors import FileFormatError
from genhoi_core.fileio import atomic_write_text, check_output_dir, sigterm_raises, staged_output_dir
from genhoi_core.progress import is_terminal

_OUTPUT_NAMES = frozenset({"sequence.npz", "session.mcap", "animation.gif", "summary.json"})  # what one run writes
_MAX_CANDIDATES = 16  # = genhoi_core.pipeline.MAX_CANDIDATES (not imported here: --help stays light)
_MAX_THREADS = 256  # torch intra-op threads (more than any CPU here; a typo like 1000 is refused)
_MAX_SEED = 2**63 - 1  # seeds are non-negative int64 (torch.Generator.manual_seed, numpy)
# m; = genhoi_core.stages.placing.DEFAULT_SUPPORT_HEIGHT_M and SUPPORT_HEIGHT_RANGE_M (--help stays light)
_SUPPORT_HEIGHT_M, _SUPPORT_HEIGHT_RANGE_M = 0.4, (0.2, 1.0)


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
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (created if missing; its files appear together at the end)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the previous run in a non-empty --out (only folders holding genhoi outputs)")
    parser.add_argument("--seed", type=_seed, default=0, help="random seed; equal inputs and seed give equal output")
    parser.add_argument("--frames", type=int, default=120, help="frames at 30 fps (default 120 = 4 s)")
    parser.add_argument("--sampler", choices=("ddim", "ddpm"), default="ddim",
                        help="ddim (default, --steps steps) or ddpm (1000 steps, as CHOIS samples)")
    parser.add_argument("--steps", type=int, default=50, help="DDIM denoising steps (default 50)")
    parser.add_argument("--no-guidance", action="store_true", help="switch off reconstruction guidance")
    parser.add_argument("--motion", metavar="FILE",
                        help="human motion to follow: a genhoi sequence .npz or an AMASS-style .npz")
    parser.add_argument("--motion-source", choices=("prior", "retrieval"), default=None,
                        help="where the motion comes from without --motion: 'retrieval' (a motion library motion "
                             "of the interaction type the text asks for, made for an object of this size) or "
                             "'prior' (sampled from the text + object prior) (default: retrieval with the "
                             "shipped weights)")
    parser.add_argument("--weights", metavar="DIR", help="weights directory (default: the shipped weights)")
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    parser.add_argument("--no-video", action="store_true", help="skip the GIF")
    parser.add_argument("--candidates", type=_candidates, default=4, metavar="N",
                        help="best-of-N: generate N candidates as one batch, check each in MuJoCo and keep the "
                             "best (a plausible one first); 1-16, default 4")
    parser.add_argument("--no-finishing", action="store_true",
                        help="skip stage 3's contact-consistent finishing (the raw ContactDM output; for ablations)")
    parser.add_argument("--no-sim", action="store_true",
                        help="skip the MuJoCo check (then best-of-N cannot choose: one candidate, unchecked)")
    parser.add_argument("--support-height", type=_support_height, default=None, metavar="M",
                        help="height in metres of the shelf or table that a text like \"put the box on the shelf\" "
                             f"places the object on (it is added to the scene under the object); "
                             f"{_SUPPORT_HEIGHT_RANGE_M[0]:g}-{_SUPPORT_HEIGHT_RANGE_M[1]:g}; default: the height "
                             f"the text writes out (\"the 70 cm shelf\"), else {_SUPPORT_HEIGHT_M:g}")
    parser.add_argument("--threads", type=_threads, default=None, metavar="N",
                        help="torch CPU threads (default: one per candidate generated, up to the CPU count; "
                             "a single 120-frame candidate is too small to split and runs faster on one)")
    parser.set_defaults(func=run)


class _StageProgress:
    """Progress of the pipeline stages (motion prior, keyframes, diffusion...) on ``stream``.

    On a terminal: one tqdm bar per stage, replaced by the next. Elsewhere (a log
    file, a pipe, CI): no bars -- their carriage-return redraws would write a
    fragment per step -- but one line per finished stage with its wall time.
    """

    def __init__(self, *, stream=None):
        self._stream = stream if stream is not None else sys.stderr
        self._tty = is_terminal(self._stream)
        self._bar = None
        self._stage = None
        self._started = 0.0
        self._steps = 0

    def __call__(self, stage: str, step: int, total: int) -> None:
        if stage != self._stage:
            self.close()
            self._stage, self._started = stage, time.perf_counter()
            if self._tty:
                from tqdm import tqdm

                self._bar = tqdm(total=max(total, 1), desc=stage, unit="step", file=self._stream, leave=False)
        self._steps = max(self._steps, min(step + 1, max(total, 1)))
        if self._bar is not None:
            self._bar.n = min(step + 1, self._bar.total)
            self._bar.refresh()

    def close(self) -> None:
        """End the current stage (its bar, or its log line)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self._stage is not None:
            print(f"genhoi generate: {self._stage} {time.perf_counter() - self._started:.2f} s "
                  f"({self._steps} steps)", file=self._stream, flush=True)
        self._stage, self._steps = None, 0


def _load_motion(path: str):
    from genhoi_core.sequence import HOISequence, check_npz_size

    if Path(path).is_file():
        check_npz_size(path)  # before either reader inflates it (the AMASS reader has no limit of its own)
    try:
        return HOISequence.load_npz(path)
    except FileFormatError:
        from genhoi_core.data.loaders import load_amass

        return load_amass(path)


def _int_in(low: int, high: int, shown: str | None = None):
    """An argparse type: an integer in [low, high] (``shown`` names the upper bound in the error)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low}, {shown or high}], got {text}")
        return value
    return parse


_candidates = _int_in(1, _MAX_CANDIDATES)
_threads = _int_in(1, _MAX_THREADS)
_seed = _int_in(0, _MAX_SEED, "2^63 - 1")


def _support_height(text: str) -> float:
    """An argparse type: a height in metres within _SUPPORT_HEIGHT_RANGE_M."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of metres, got {text!r}") from None
    low, high = _SUPPORT_HEIGHT_RANGE_M
    if not low <= value <= high:  # NaN fails this too
        raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}] m, got {text}")
    return value


def _holds_only_outputs(folder: Path) -> bool:
    """True when every entry of ``folder`` is a file a previous run wrote (so --overwrite may replace it)."""
    return all(entry.name in _OUTPUT_NAMES and entry.is_file() and not entry.is_symlink()
               for entry in folder.iterdir())


def _prepare_out(out: str, *, overwrite: bool) -> Path:
    """The validated absolute --out (refused: empty, a link, a foreign or non-empty folder without --overwrite)."""
    return check_output_dir(out, overwrite=overwrite, is_replaceable=_holds_only_outputs)


def _thread_count(args) -> int:
    """--threads, else one per candidate the run generates (1 with --no-sim), up to the CPU count."""
    if args.threads is not None:
        return args.threads
    return max(1, min(os.cpu_count() or 1, 1 if args.no_sim else args.candidates))


def run(args) -> int:
    threads = _thread_count(args)
    if "torch" not in sys.modules:  # a fresh process: OpenMP reads this once, when torch loads (0.6 s faster at 1)
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _run(args)
    finally:  # in-process callers (tests, notebooks) keep their own setting
        torch.set_num_threads(previous)


def _run(args) -> int:
    from genhoi_core.geometry.mesh import ObjectMesh
    from genhoi_core.metrics import evaluate_sequence
    from genhoi_core.models.guidance import GuidanceConfig
    from genhoi_core.models.loading import resolve_device
    from genhoi_core.pipeline import GenHOIPipeline, SamplerOptions

    out = _prepare_out(args.out, overwrite=args.overwrite)
    device = resolve_device(args.device)
    mesh = ObjectMesh.load(args.object)
    sampler = SamplerOptions(name=args.sampler, steps=args.steps,
                             guidance=GuidanceConfig(enabled=not args.no_guidance))
    motion = _load_motion(args.motion) if args.motion else None
    # everything is written into a private staging folder that replaces --out in one step at the end
    with sigterm_raises("genhoi generate"), staged_output_dir(out) as stage:
        started = time.perf_counter()
        pipeline = GenHOIPipeline.from_pretrained(args.weights, device=str(device))
        load_s = time.perf_counter() - started
        progress = _StageProgress()
        result = pipeline.generate(args.text, mesh, motion=motion, motion_source=args.motion_source,
                                   num_frames=args.frames, seed=args.seed, sampler=sampler, callback=progress,
                                   candidates=1 if args.no_sim else args.candidates,
                                   finishing=not args.no_finishing,
                                   verify_physics=not args.no_sim, support_height_m=args.support_height)
        progress.close()
        seq = result.sequence
        seq.object_mesh_uri = str(Path(args.object).resolve())
        run_id = secrets.token_hex(8)  # also in sequence.npz: ties each file to its summary.json
        seq.metadata["run_id"] = run_id
        seq.save_npz(stage / "sequence.npz")
        paths = {"sequence": str(out / "sequence.npz")}
        from genhoi_core.export.mcap_writer import write_mcap

        write_mcap(seq, stage / "session.mcap")
        paths["mcap"] = str(out / "session.mcap")
        if not args.no_video:
            from genhoi_core.export.render import render_gif

            render_gif(seq, stage / "animation.gif")
            paths["animation"] = str(out / "animation.gif")
        summary = {"run_id": run_id, "text": seq.text, "object": args.object, "frames": seq.num_frames,
                   "fps": seq.fps, "seed": args.seed, "sampler": args.sampler,
                   "steps": args.steps if args.sampler == "ddim" else 1000,
                   "guidance": not args.no_guidance, "motion_source": result.motion_source,
                   "keyframes": result.keyframes, "weights_load_s": round(load_s, 3),
                   "timings_s": {k: round(v, 3) for k, v in result.timings_s.items()},
                   "geometric_metrics": evaluate_sequence(seq), "files": paths}
        summary["finishing"] = not args.no_finishing
        summary["candidates"] = [c.to_dict() for c in result.candidates]
        if result.report is not None:  # the chosen candidate's check, run by the pipeline's verifier
            summary["plausibility"] = result.report.to_dict()
        atomic_write_text(stage / "summary.json", json.dumps(summary, indent=2, default=float))
    _print_summary(summary)
    return 0


def _print_summary(summary: dict) -> None:
    print(f"text: {summary['text']!r}  frames: {summary['frames']} @ {summary['fps']:g} fps  "
          f"motion: {summary['motion_source']}  generation: {summary['timings_s']['total']:.2f} s")
    for key, value in summary["geometric_metrics"].items():
        print(f"  {key:28s} {value:.4g}" if isinstance(value, float) else f"  {key:28s} {value}")
    report = summary.get("plausibility")
    candidates = summary.get("candidates", [])
    if report:
        passed = sum(c["verdict"] == "plausible" for c in candidates)
        print(f"MuJoCo plausibility: {report['verdict']} ({passed} of {len(candidates)} candidates plausible)")
        for reason in report.get("reasons", []):
            print(f"  - {reason}")
    chosen = next((c for c in candidates if c.get("chosen") and "text_compliance" in c), None)
    if chosen:  # plausible is not enough: did the object do what the text asks?
        rule = chosen["text_compliance"]
        followed = sum(c.get("text_compliance", {}).get("passed", False) for c in candidates)
        print(f"text rule ({rule['interaction']}): {'followed' if rule['passed'] else 'NOT followed'} "
              f"({followed} of {len(candidates)} candidates follow it)\n  - {rule['reason']}")
    for name, path in summary["files"].items():
        print(f"{name:10s} {path}")
