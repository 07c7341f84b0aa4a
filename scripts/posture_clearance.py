"""How far the generator's head stays above its pelvis, and how upright it walks.

.venv/bin/python scripts/posture_clearance.py --num 100 [--head-clearance-cost 0]
.venv/bin/python scripts/posture_clearance.py --num 10 --interaction carry_one_hand --split seen
.venv/bin/python scripts/posture_clearance.py --library genhoi_core/weights/motion_library.npz

Generates seeds 0..NUM-1 (default split and type mix) and prints, over the sequences, the
percentiles of the lowest head-joint height above the pelvis joint and how many fall under
0.10 m (a torso about flat) and under 0 (head below the pelvis), overall and per type; per type
also the median pelvis height over the frames where the body walks (root faster than 0.3 m/s), the
median of the sequences that walk at least 10 frames: 0.95 m is standing straight, a body that walks
much lower walks crouched. ``--interaction`` and ``--split`` fix the generator's type and split.
``--head-clearance-cost 0`` switches the posture planner's squat preference off
(genhoi_core.data.motion._HEAD_CLEARANCE_COST), for comparison. ``--library`` reports the
same figures for the motions of a motion library file instead.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from genhoi_core import rotations, skeleton
from genhoi_core.data import motion
from genhoi_core.data.generator import generate_sequence
from genhoi_core.motion_library import MotionLibrary

_FLAT_M = 0.10  # head within this of the pelvis height: the torso is about flat
_WALK_SPEED = 0.3  # m/s; the root moving faster than this: the body walks
_MIN_WALK_FRAMES = 10  # a sequence walking fewer frames has no walking height


def _generated(num: int, interaction: str | None, split: str | None):
    for seed in range(num):
        seq = generate_sequence(seed, interaction=interaction, split=split or "seen")
        yield seq.metadata["interaction"], seq.joints


def _walking_pelvis_height(joints: np.ndarray, fps: float = 30.0) -> float:
    """m: median pelvis height over the walking frames (NaN when it walks fewer than _MIN_WALK_FRAMES)."""
    speed = np.linalg.norm(np.diff(joints[:, 0, :2], axis=0), axis=1) * fps
    walking = speed > _WALK_SPEED
    return float(np.median(joints[1:][walking, 0, 2])) if walking.sum() >= _MIN_WALK_FRAMES else float("nan")


def _library_motions(path: str):
    library = MotionLibrary.load(path)
    for i in range(len(library)):
        local = rotations.rot6d_to_matrix(library.local_rot6d[i].astype(np.float64))
        joints, _ = skeleton.forward_kinematics(library.root_pos[i].astype(np.float64), local,
                                                library.rest_offsets[i].astype(np.float64))
        yield (str(library.interactions[i]) if library.interactions is not None else "any"), joints


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num", type=int, default=100, help="seeds 0..NUM-1")
    parser.add_argument("--head-clearance-cost", type=float, default=None,
                        help="override the planner's cost per metre of head clearance below 0.30 m")
    parser.add_argument("--library", default=None, help="a motion library .npz to measure instead of the generator")
    parser.add_argument("--interaction", default=None, help="generate this type only (default: the mix)")
    parser.add_argument("--split", default=None, help="generator split (default: seen)")
    args = parser.parse_args()
    if args.head_clearance_cost is not None:
        motion._HEAD_CLEARANCE_COST = float(args.head_clearance_cost)
    lowest, walking = defaultdict(list), defaultdict(list)
    source_motions = (_library_motions(args.library) if args.library
                      else _generated(args.num, args.interaction, args.split))
    for kind, joints in source_motions:
        clearance = joints[:, skeleton.joint_index("head"), 2] - joints[:, skeleton.joint_index("pelvis"), 2]
        lowest[kind].append(float(clearance.min()))
        walking[kind].append(_walking_pelvis_height(joints))
    every = np.concatenate([np.asarray(v) for v in lowest.values()])
    source = args.library or f"generator, head-clearance cost {motion._HEAD_CLEARANCE_COST:g} per m"
    print(f"{len(every)} sequences ({source}): lowest head "
          f"above pelvis p0 {every.min():.3f} m, p5 {np.percentile(every, 5):.3f} m, "
          f"p10 {np.percentile(every, 10):.3f} m, p25 {np.percentile(every, 25):.3f} m, "
          f"median {np.median(every):.3f} m;"
          f" under {_FLAT_M:.2f} m: {(every < _FLAT_M).sum()}, under 0: {(every < 0).sum()}")
    for kind, values in sorted(lowest.items()):
        heights = np.asarray(walking[kind])
        walks = heights[np.isfinite(heights)]
        walk = f"walking pelvis median {np.median(walks):.2f} m ({len(walks)} walk)" if len(walks) else "no walk"
        print(f"  {kind:15s} {len(values):3d} sequences, lowest {min(values):.3f} m, median {np.median(values):.3f} m; "
              f"{walk}")


if __name__ == "__main__":
    main()
