"""Why one result does or does not do what its text asks: every candidate, traced.

.venv/bin/python scripts/trace_result.py --data DIR/test_cross_dataset --object pb_duck --seed 21 \
    --text "Pick up the rubber duck with your left hand and place it to your right."
.venv/bin/python scripts/trace_result.py --mesh DIR/heldout/random_905.stl --seed 46 --text "hoist the object up"
.venv/bin/python scripts/trace_result.py --library drag_one_hand

For one (object of a built split, text, seed) of default ``genhoi generate``: the object's size and
mass (the MuJoCo check's density), then per candidate the retrieved library motion (its text, its
object's height and its lowest hand), the MuJoCo verdict and reasons, the text rule's reason, and
what finishing did (phases, dropped grasps, frames the object waited for a late hand).
``--library TYPE`` lists the shipped motion library's motions of a type the same way.
"""

from __future__ import annotations

import argparse

import numpy as np

from genhoi_core import skeleton
from genhoi_core.data.store import HOIStore
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.geometry.rest_pose import rest_geometry
from genhoi_core.motion_library import MotionLibrary, object_size
from genhoi_core.pipeline import GenHOIPipeline
from genhoi_core.simulation import model as sim_model

_HANDS = [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]


def _motion_line(library: MotionLibrary, index: int) -> str:
    joints = library._motion(index, "", 0.0, num_frames=library.root_pos.shape[1]).joints
    lowest_hand = joints[:, _HANDS, 2].min(axis=0)  # metres, left and right
    text = library.texts[int(np.flatnonzero(library.text_motion == index)[0])]
    return (f"library motion {index}: object height {library.object_sizes[index, 2]:.2f} m, lowest hand "
            f"L {lowest_hand[0]:.2f} / R {lowest_hand[1]:.2f} m: {text}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", help="a built split (genhoi data build), holding --object")
    parser.add_argument("--object", help="object name in --data")
    parser.add_argument("--mesh", help="a mesh file instead of --data/--object (a held-out mesh)")
    parser.add_argument("--text", help="the prompt")
    parser.add_argument("--seed", type=int, default=0, help="generation seed")
    parser.add_argument("--library", metavar="TYPE", help="list the shipped library's motions of this type")
    parser.add_argument("--weights", default=None, help="a weights folder other than the shipped one")
    args = parser.parse_args()
    pipeline = GenHOIPipeline.from_pretrained(args.weights)
    library = pipeline.motion_library
    if args.library:
        for index in np.flatnonzero(library.interactions == args.library):
            print(_motion_line(library, int(index)))
        return
    if not (args.text and (args.mesh or (args.data and args.object))):
        parser.error("--text and --data/--object or --mesh are required (or --library TYPE)")
    mesh = ObjectMesh.load(args.mesh) if args.mesh else HOIStore(args.data).mesh(args.object)
    name = args.mesh or args.object
    physics = sim_model.object_physics(mesh)
    print(f"{name}: extent {np.round(mesh.canonicalised()[0].extent, 2)} m, as it rests (larger, smaller, "
          f"height) {np.round(object_size(mesh, rest_geometry(mesh).tilt), 2)} m, mass {physics.mass_kg:.1f} kg; "
          f"read as {pipeline.text_interaction(args.text)}")
    result = pipeline.generate(args.text, mesh, seed=args.seed)
    for candidate in result.candidates:
        finishing = candidate.sequence.metadata.get("finishing", {})
        print(f"candidate {candidate.index}{' (chosen)' if candidate.chosen else ''}: {candidate.report.verdict}; "
              f"{'; '.join(candidate.report.reasons) or 'no failure'}")
        print(f"  text rule: {candidate.compliance.reason}")
        print(f"  finishing: phases {[(p['start'], p['stop'], p['mode'], p['hands']) for p in finishing['phases']]}, "
              f"dropped {[(p['start'], p['stop']) for p in finishing['unreachable_phases_dropped']]}, "
              f"waits {finishing['object_waits_frames']}")
    retrieved = result.sequence.metadata.get("retrieval", {})
    if "library_index" in retrieved:
        mirrored = " (mirrored: the text names the other side)" if retrieved.get("retrieval_mirrored") else ""
        print("chosen candidate's " + _motion_line(library, int(retrieved["library_index"])) + mirrored)


if __name__ == "__main__":
    main()
