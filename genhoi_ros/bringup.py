# SPDX-License-Identifier: Apache-2.0
"""Launch-free bringup: the generator and replay nodes in one process.

``genhoi bringup [--params config/genhoi.yaml] [--namespace NS] [--use-sim-time]
[--record out.mcap]`` (or
:func:`run`) starts the same nodes as ``launch/genhoi.launch.py`` with the same
ros2 params YAML, on one MultiThreadedExecutor, until SIGINT or SIGTERM; then it
cancels the running generation, ends waiting goals, destroys the nodes, shuts
rclpy down and returns 0. It needs neither ``launch`` nor ``ros2cli`` (the PyPI
ROS wheels have neither).

The YAML is the ros2 params form (``<node>: ros__parameters: {...}``, plus
``/**`` for all nodes); it is read with PyYAML and handed to the node
constructors as ``parameter_overrides``, so a bad value fails start-up with the
parameter's reason, as with ``--ros-args --params-file``.

``--record out.mcap`` writes every generated trajectory as an MCAP file of
standard messages (:func:`genhoi_core.export.mcap_writer.write_mcap`: JointState,
PoseStamped, MarkerArray, String under ``/genhoi``), numbered in order:
``out_001.mcap``, ``out_002.mcap``..., skipping names that exist (a restarted session never
overwrites a recording). Files are written on a background thread;
shutdown waits for them.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import os
from pathlib import Path
import re
import signal
import sys
import threading
import time
from typing import NoReturn

from genhoi_core.errors import GenHOIError

NODE_NAMES = ("generator", "replay")
SHUTDOWN_GRACE_S = 5.0  # s: how long a running generation may take to stop after SIGTERM


def default_params_file() -> Path | None:
    """Return the installed ``config/genhoi.yaml`` of genhoi_ros, or None."""
    try:
        from genhoi_ros.mesh_uri import package_share

        path = package_share() / "config" / "genhoi.yaml"
    except GenHOIError:
        return None
    return path if path.is_file() else None


_PARAM_SCALARS = (bool, int, float, str)  # ROS parameter types; a list must hold one of them only


def _check_param_value(name: str, value) -> None:
    """Raise GenHOIError for a value no ROS parameter can hold (a mixed-type list, a date...)."""
    if isinstance(value, list):
        kinds = {type(item) for item in value}
        if len(kinds) > 1 or not kinds <= set(_PARAM_SCALARS):
            found = ", ".join(sorted(k.__name__ for k in kinds))
            raise GenHOIError(f"parameter {name!r}: a list must hold one type (bool, int, float or str), "
                              f"got {found}")
    elif value is not None and type(value) not in _PARAM_SCALARS:  # None: the parameter stays unset
        raise GenHOIError(f"parameter {name!r}: {type(value).__name__} is not a ROS parameter type")


def _flatten(values: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            _check_param_value(name, value)
            out[name] = value
    return out


def load_params_file(path: str | os.PathLike) -> dict[str, dict]:
    """``{node name: {parameter: value}}`` from a ros2 params YAML (``/**`` merged into each)."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise GenHOIError(f"cannot read the params file {path}: {err.strerror or err}") from None
    except yaml.YAMLError as err:
        raise GenHOIError(f"{path} is not valid YAML: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise GenHOIError(f"{path}: expected a mapping of node names to 'ros__parameters'")
    nodes: dict[str, dict] = {}
    for key, section in data.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters", {}), dict):
            raise GenHOIError(f"{path}: '{key}' must hold a 'ros__parameters' mapping")
        nodes[str(key).lstrip("/")] = _flatten(section.get("ros__parameters") or {})
    shared = nodes.pop("**", {})
    result = {name: dict(shared) for name in NODE_NAMES}
    result.update({name: {**shared, **own} for name, own in nodes.items()})
    return result


_NAMESPACE_RE = re.compile(r"^/?([A-Za-z][A-Za-z0-9_]*)(/[A-Za-z][A-Za-z0-9_]*)*$")


def check_namespace(namespace: str) -> str:
    """``namespace`` as an absolute ROS namespace ('' stays ''), or GenHOIError naming the rule."""
    if not namespace or namespace == "/":
        return ""
    if not _NAMESPACE_RE.match(namespace):
        raise GenHOIError(f"namespace {namespace!r} is not a ROS namespace (letters, digits, '_', tokens "
                          "separated by '/', each starting with a letter)")
    return namespace if namespace.startswith("/") else "/" + namespace


def parameter_overrides(values: dict):
    """Return rclpy Parameters from ``{name: value}`` (an empty list is taken as a string array)."""
    from rclpy.parameter import Parameter

    return [Parameter(name, Parameter.Type.STRING_ARRAY, []) if value == [] else Parameter(name, value=value)
            for name, value in values.items()]


class Recorder:
    """Writes each trajectory the generator publishes to ``<stem>_<NNN>.mcap``."""

    def __init__(self, path: str | os.PathLike, logger):
        path = Path(path)
        if path.suffix != ".mcap":
            path = path.with_name(path.name + ".mcap")
        path.parent.mkdir(parents=True, exist_ok=True)
        self._base, self._logger = path, logger
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="genhoi-record")

    def __call__(self, seq, msg) -> None:
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self._pool.submit(self._write, seq, msg.header.frame_id, stamp_ns)

    def _write(self, seq, frame_id: str, stamp_ns: int) -> None:
        from genhoi_core.export.mcap_writer import write_mcap
        from genhoi_core.fileio import free_path

        target = self._base
        try:
            target = free_path(self._base, always_number=True)  # a restarted session never overwrites a file
            write_mcap(seq, target, frame_id=frame_id, start_time_ns=stamp_ns, overwrite=False)
            self._logger.info(f"recorded {seq.num_frames} frames to {target}")
        except Exception as err:  # noqa: BLE001 - a failed recording must not stop the session
            self._logger.error(f"recording to {target} failed: {err}")

    def close(self) -> None:
        self._pool.shutdown(wait=True)


def serve(make_nodes, *, args=None, stop: threading.Event | None = None, install_signal_handlers: bool = True,
          on_started=None, on_stopped=None) -> int:
    """Spin ``make_nodes(context)`` on a MultiThreadedExecutor until SIGINT/SIGTERM or ``stop``; returns 0.

    The shared run loop of bringup and of each node's ``main``. rclpy's own
    signal handlers are off: a signal sets ``stop``; then every node with a
    ``begin_shutdown`` method is told to stop and given up to SHUTDOWN_GRACE_S
    to become ``is_idle()`` (the running generation ends at its next denoising
    step, waiting goals are aborted, so each client gets a result); then the
    executor stops, the nodes are destroyed and the context shut down.
    ``args``: command-line arguments for rclpy (``--ros-args ...``).
    ``on_started(nodes)`` / ``on_stopped(nodes)``: hooks (recording).
    """
    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = stop or threading.Event()
    if install_signal_handlers:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
    context = rclpy.Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    nodes, executor, spinner = [], None, None
    try:
        nodes = list(make_nodes(context))
        if on_started is not None:
            on_started(nodes)
        executor = MultiThreadedExecutor(num_threads=4, context=context)
        for node in nodes:
            executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, name="genhoi-spin", daemon=True)
        spinner.start()
        while not stop.wait(0.2):
            pass
        stoppable = [node for node in nodes if hasattr(node, "begin_shutdown")]
        for node in stoppable:
            node.begin_shutdown()
        deadline = time.monotonic() + SHUTDOWN_GRACE_S
        while not all(node.is_idle() for node in stoppable) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=2.0)
        if spinner is not None:
            spinner.join(timeout=2.0)
        if on_stopped is not None:
            on_stopped(nodes)
        for node in reversed(nodes):
            node.destroy_node()
        context.try_shutdown()
    return 0


def main_for(node_class, name: str, args=None) -> NoReturn:
    """Run one node as ``main`` (``ros2 run genhoi_ros <name>``): serve it, then leave the process.

    Exit status 0 after a clean shutdown, 1 when the node cannot start. The
    process ends with ``os._exit`` once the nodes are destroyed, rclpy is shut
    down and the streams are flushed: the interpreter's own finalisation (torch,
    the DDS library's static objects) took 1.6 s (replay) to 3.2 s (generator)
    more on the loaded project machine, and with two nodes that passed
    launch's 5 s SIGINT-to-SIGTERM escalation (exit code -15 in
    tests/test_launch.py). Skipping it was measured to leave no /dev/shm segments.
    """
    import rclpy
    from rclpy.exceptions import ParameterException

    try:
        status = serve(lambda context: [node_class(context=context)], args=args)
    except (GenHOIError, ParameterException) as err:  # weights missing, bad parameter value...
        rclpy.logging.get_logger(name).fatal(f"cannot start: {err}")
        status = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def run(params_file: str | os.PathLike | None = None, *, record: str | os.PathLike | None = None,
        namespace: str = "", use_sim_time: bool = False, install_signal_handlers: bool = True,
        stop: threading.Event | None = None, pipeline=None) -> int:
    """``genhoi bringup``: generator + replay until SIGINT/SIGTERM (or ``stop``); returns 0.

    ``namespace``: the nodes' namespace (``robot1`` -> ``/robot1/generator/...``);
    every genhoi topic is relative, so a second bringup in another namespace is
    independent (give it a ``frame_prefix`` parameter too, for /tf).
    ``use_sim_time``: stamps and the stream follow ``/clock``.
    Raises GenHOIError for a bad params file or a node that cannot start
    (weights missing, bad parameter value, bad namespace). ``pipeline``: a ready
    pipeline for the generator (tests).
    """
    from rclpy.exceptions import ParameterException

    from genhoi_ros.generator_node import GeneratorNode
    from genhoi_ros.replay_node import ReplayNode

    params_file = params_file or default_params_file()
    values = load_params_file(params_file) if params_file else {name: {} for name in NODE_NAMES}
    recorders: list[Recorder] = []
    namespace = check_namespace(namespace)
    if use_sim_time:
        for name in NODE_NAMES:
            values.setdefault(name, {})["use_sim_time"] = True

    def make_nodes(context):
        nodes = []
        try:
            nodes.append(GeneratorNode(context=context, pipeline=pipeline, namespace=namespace,
                                       parameter_overrides=parameter_overrides(values.get("generator", {}))))
            nodes.append(ReplayNode(context=context, namespace=namespace,
                                    parameter_overrides=parameter_overrides(values.get("replay", {}))))
        except ParameterException as err:
            for node in nodes:
                node.destroy_node()
            raise GenHOIError(f"bad parameter in {params_file or 'the defaults'}: {err}") from None
        for node, name in zip(nodes, NODE_NAMES):
            unknown = sorted(n for n in values.get(name, {}) if not node.has_parameter(n))
            if unknown:
                node.get_logger().warning(f"{params_file}: unknown parameters ignored: {', '.join(unknown)}")
        if record:
            recorders.append(Recorder(record, nodes[0].get_logger()))
            nodes[0].add_trajectory_listener(recorders[0])
        nodes[0].get_logger().info(f"genhoi bringup running (params {params_file or 'defaults'}); "
                                   "SIGINT/SIGTERM to stop")
        return nodes

    def close_recorders(_nodes):
        for recorder in recorders:
            recorder.close()

    return serve(make_nodes, stop=stop, install_signal_handlers=install_signal_handlers,
                 on_stopped=close_recorders)
