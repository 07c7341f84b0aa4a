# SPDX-License-Identifier: Apache-2.0
"""``genhoi bringup``: the ROS 2 generator + replay nodes in one process, without ``launch``.

This is a ``genhoi.cli`` entry-point plugin (setup.py): genhoi_core's CLI finds
it through package metadata and never imports ROS code itself. rclpy is only
imported when the subcommand runs.
"""

from __future__ import annotations


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "bringup", help="run the ROS 2 generator and replay nodes (no launch needed)",
        description="Run the genhoi ROS 2 nodes (generator + replay) in one process with a ros2 params YAML, "
                    "until SIGINT/SIGTERM; exits 0 after a clean shutdown. See docs/ros.md.")
    parser.add_argument("--params", metavar="YAML", default=None,
                        help="ros2 params file (generator: / replay: ros__parameters); "
                             "default: the installed config/genhoi.yaml")
    parser.add_argument("--namespace", metavar="NS", default="",
                        help="ROS namespace of both nodes, e.g. robot1 (topics become /robot1/generator/...); "
                             "set a frame_prefix parameter too when several instances share /tf")
    parser.add_argument("--use-sim-time", action="store_true",
                        help="stamp and stream in /clock time (sets use_sim_time on both nodes)")
    parser.add_argument("--record", metavar="OUT.mcap", default=None,
                        help="write each generated trajectory as OUT_001.mcap, OUT_002.mcap, ... "
                             "(standard ROS 2 messages)")
    parser.set_defaults(func=_run)


def _run(args) -> int:
    try:
        from genhoi_ros.bringup import run
    except ImportError as err:
        from genhoi_core.errors import GenHOIError

        raise GenHOIError(f"genhoi bringup needs rclpy and genhoi_msgs ({err}); run `make bootstrap`") from None
    return run(args.params, record=args.record, namespace=args.namespace, use_sim_time=args.use_sim_time)
