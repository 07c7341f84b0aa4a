"""The ``genhoi`` command line: one entry point, one module per subcommand group.

Each ``genhoi_core.cli.<group>`` module exposes ``add_parser(subparsers)`` that
registers its subcommands with ``func=...``. Bad input (any GenHOIError) is
reported on stderr with exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import os
import sys
from importlib.metadata import entry_points

from genhoi_core import __version__
from genhoi_core.errors import GenHOIError

_GROUPS = ("generate", "batch", "data", "train", "eval", "sim")  # modules under genhoi_core.cli
_PLUGIN_GROUP = "genhoi.cli"  # entry points of other packages (genhoi_ros adds `bringup`)

_DESCRIPTION = """\
genhoi: text + object mesh -> 4D human-object interaction (GenHOI), checked in MuJoCo.

  genhoi generate "lift the box and put it down" --object box.obj --out out/
  genhoi sim check out/sequence.npz --json report.json
  genhoi data build --out data/ --num 5000 --seed 0
  genhoi train anchornet --data data/ --config small
  genhoi eval anchornet --train data/ --split unseen=data_unseen/ --out eval/
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="genhoi", description=_DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"genhoi {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for group in _GROUPS:
        try:
            module = importlib.import_module(f"genhoi_core.cli.{group}")
        except ModuleNotFoundError as err:
            if err.name != f"genhoi_core.cli.{group}":
                raise
            continue  # that part of genhoi is not built in this checkout
        module.add_parser(subparsers)
    for entry in sorted(entry_points(group=_PLUGIN_GROUP), key=lambda e: e.name):
        try:
            add = entry.load()
        except ImportError as err:  # the plugin's package is broken or half-installed
            print(f"genhoi: skipping subcommand {entry.name!r}: {err}", file=sys.stderr)
            continue
        add(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except GenHOIError as err:
        print(f"genhoi {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"genhoi {args.command}: interrupted", file=sys.stderr)
        return 130


def console_main() -> None:
    """The ``genhoi`` console script: :func:`main`, then exit without the interpreter's module teardown.

    Tearing down torch alone costs 0.5 s after the work is done (benchmarks/bench_cold_cli.py). Every output is
    closed (written to a staging folder and renamed) before ``main`` returns; the atexit handlers
    still run and the standard streams are flushed, so skipping the teardown loses nothing.
    """
    code = main()
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    console_main()
