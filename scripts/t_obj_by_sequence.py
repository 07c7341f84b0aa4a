"""Where GenHOI's T_obj comes from: per sequence, GenHOI (full) against keyframe interpolation.

.venv/bin/python scripts/t_obj_by_sequence.py --data DIR/test_seen [--count 32] [--worst 8] [--weights W]

DIR/test_SPLIT is a test split as ``genhoi eval --data-dir DIR`` builds it. For each of its first
COUNT sequences, both rows exactly as Tables 1-3 generate them (``evaluation.generation``: the
ground-truth motion as input, seed = index, DDIM-10 + guidance, best of 4 with finishing), this
prints T_obj (cm) of each, the mean object-position error (cm) before the first keyframe, between the
keyframes and after the last, and what finishing did with GenHOI's phases (mode, dropped). Then
the means, which are the tables' T_obj of the two rows on those sequences, and the WORST sequences
by how much GenHOI loses to interpolation.
"""

from __future__ import annotations

import argparse

import numpy as np

from genhoi_core import representation as rep
from genhoi_core.data.store import HOIStore
from genhoi_core.evaluation.generation import generate_methods, sampler_options
from genhoi_core.metrics import evaluate_sequence
from genhoi_core.pipeline import GenHOIPipeline

ROWS = {"genhoi": "GenHOI", "interpolation": "interpolation"}


def _segments(seq, gt, keyframes) -> str:
    error = np.linalg.norm(seq.object_pos - gt.object_pos, axis=1) * 100.0  # cm
    first, last = keyframes[0], keyframes[-1]
    parts = (error[:first], error[first:last + 1], error[last + 1:])
    return " / ".join(f"{p.mean():5.1f}" for p in parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="a test split folder (genhoi eval --data-dir DIR: DIR/test_*)")
    parser.add_argument("--count", type=int, default=32, help="its first COUNT sequences (default 32, the tables')")
    parser.add_argument("--worst", type=int, default=8, help="list this many where GenHOI loses most")
    parser.add_argument("--weights", default=None, help="a weights folder other than the shipped one")
    args = parser.parse_args()
    store = HOIStore(args.data)
    pipeline = GenHOIPipeline.from_pretrained(args.weights)
    keyframes = rep.keyframe_indices(rep.WINDOW_FRAMES, pipeline.contactdm.config.num_keyframes)
    t_obj = {row: [] for row in ROWS}
    lines = []
    for i in range(min(args.count, len(store))):
        gt = store.sequence(i)
        out = generate_methods(pipeline, gt, sampler=sampler_options(10), seed=i, methods=tuple(ROWS))
        finishing = out["genhoi"].metadata.get("finishing", {})
        phases = [(p["start"], p["stop"], p["mode"]) for p in finishing.get("phases", [])]
        dropped = [(p["start"], p["stop"]) for p in finishing.get("unreachable_phases_dropped", [])]
        cells = []
        for row, label in ROWS.items():
            t_obj[row].append(evaluate_sequence(out[row], gt)["t_obj_cm"])
            cells.append(f"{label} {t_obj[row][-1]:5.1f} cm ({_segments(out[row], gt, keyframes)})")
        lines.append((t_obj["genhoi"][-1] - t_obj["interpolation"][-1], i))
        print(f"{i:3d} {store.records[i].interaction:15s} {'; '.join(cells)}; phases {phases}, dropped {dropped}: "
              f"{gt.text}", flush=True)
    print(f"\nT_obj over {len(lines)} sequences (before the first keyframe / between / after the last, cm in "
          f"brackets above): " + ", ".join(f"{label} {np.mean(t_obj[row]):.2f} cm" for row, label in ROWS.items()))
    worst = sorted(lines, reverse=True)[:args.worst]
    print("GenHOI's largest losses to interpolation (cm): "
          + ", ".join(f"#{i} {loss:+.1f}" for loss, i in worst))


if __name__ == "__main__":
    main()
