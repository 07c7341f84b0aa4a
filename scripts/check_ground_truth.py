"""The MuJoCo verdict of a built split's ground truth, and whether each object rests as it is stored.

.venv/bin/python scripts/check_ground_truth.py --data DIR/test_cross_dataset --count 24

Per sequence: index, object, interaction type, ``tilted`` where the stored mesh cannot stand as it
is (its rest pose, ``genhoi_core.geometry.rest_pose``, is not the identity up to a turn about the
vertical), the verdict of ``check_plausibility`` and its first reason; then the counts. The
generator's data is what the networks learn from and what the tables compare with, so a ground
truth that fails the check is a defect of the data, not of the model.
"""

from __future__ import annotations

import argparse

import numpy as np

from genhoi_core.data.store import HOIStore
from genhoi_core.geometry.rest_pose import rest_geometry
from genhoi_core.simulation import check_plausibility


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="a built split (genhoi data build)")
    parser.add_argument("--count", type=int, default=24, help="first this many sequences")
    args = parser.parse_args()
    store = HOIStore(args.data)
    count = min(args.count, len(store))
    passed, tilted_objects, objects = 0, set(), set()
    for i in range(count):
        seq = store.sequence(i)
        name = seq.metadata.get("object_name", "?")
        tilted = not np.allclose(rest_geometry(seq.object_mesh).tilt[2], [0.0, 0.0, 1.0], atol=1e-6)
        objects.add(name)
        if tilted:
            tilted_objects.add(name)
        report = check_plausibility(seq)
        passed += report.plausible
        reason = report.reasons[0][:110] if report.reasons else ""
        print(f"{i:3d} {name:16s} {seq.metadata.get('interaction', '?'):15s} {'tilted' if tilted else '':6s} "
              f"{report.verdict:11s} {reason}")
    print(f"{passed} of {count} ground truths plausible; {len(tilted_objects)} of {len(objects)} objects "
          f"cannot stand as stored")


if __name__ == "__main__":
    main()
