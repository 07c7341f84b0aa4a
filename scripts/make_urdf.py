#!/usr/bin/env python3
"""Write the genhoi humanoid URDF (sim/genhoi_human.urdf) from the skeleton.

    python scripts/make_urdf.py            # (re)write sim/genhoi_human.urdf
    python scripts/make_urdf.py --check    # exit 1 if the shipped file is stale
    python scripts/make_urdf.py -o my.urdf --height-scale 1.1

The URDF's movable joints are genhoi_core.export.ros_layout.joint_state_names(),
so robot_state_publisher + RViz show the body from /genhoi/joint_states alone.
tests/test_export.py checks that the shipped file equals a fresh generation.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from genhoi_core import skeleton  # noqa: E402
from genhoi_core.export.ros_layout import urdf_xml  # noqa: E402

DEFAULT_OUT = ROOT / "sim" / "genhoi_human.urdf"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, default=DEFAULT_OUT, help="output path (default: %(default)s)")
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 if the file differs")
    parser.add_argument("--height-scale", type=float, default=1.0,
                        help="scale every bone (BodyShape.height_scale); the shipped file uses 1.0")
    parser.add_argument("--robot-name", default="genhoi_human")
    args = parser.parse_args(argv)
    offsets = skeleton.BodyShape(height_scale=args.height_scale).offsets()
    text = urdf_xml(offsets, robot_name=args.robot_name)
    if args.check:
        current = args.out.read_text() if args.out.is_file() else None
        if current != text:
            print(f"{args.out} is {'missing' if current is None else 'stale'}; run scripts/make_urdf.py",
                  file=sys.stderr)
            return 1
        print(f"{args.out} is up to date")
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
