#!/usr/bin/env python3
"""Write the shipped MuJoCo assets sim/humanoid.xml and sim/scene.xml.

They are generated from genhoi_core/body.py (BODY_PARTS, the capsule table) and
genhoi_core/simulation/model.py, so the humanoid in MuJoCo and the body model
used by the networks and metrics are defined once. Run after changing either:

    .venv/bin/python scripts/make_sim_assets.py            # write
    .venv/bin/python scripts/make_sim_assets.py --check    # exit 1 if stale

tests/test_simulation.py fails when the shipped files differ from a fresh
generation.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from genhoi_core.simulation.model import SHIPPED_ASSETS  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "sim", help="output folder (default: sim/)")
    parser.add_argument("--check", action="store_true", help="only compare, exit 1 when a file is stale")
    args = parser.parse_args(argv)
    stale = []
    for name, generate in SHIPPED_ASSETS.items():
        path = args.out / name
        text = generate()
        if args.check:
            if not path.is_file() or path.read_text() != text:
                stale.append(path)
            continue
        args.out.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote {path}")
    if stale:
        print("stale (run scripts/make_sim_assets.py): " + ", ".join(map(str, stale)), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
