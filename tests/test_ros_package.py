# SPDX-License-Identifier: Apache-2.0
"""package.xml declares every ROS package genhoi_ros, its launch file and its tests use.

Imports are read with ``ast`` from genhoi_ros/, launch/ and the ROS tests; every
imported top-level module that is a ROS package (found in the ament index, or a
known ROS package name) must be an exec_depend (run time) or a test_depend
(tests only) under its rosdep key, and so must the executables the launch file
starts.
"""

import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[1]
# ROS packages we know to be importable Python modules (the ament index of the venv lacks launch & co.)
_KNOWN_ROS = {"rclpy", "rcl_interfaces", "ament_index_python", "launch", "launch_ros", "launch_testing",
              "launch_testing_ros", "ament_flake8", "ament_pep257", "builtin_interfaces", "action_msgs"}
_OWN = {"genhoi_core", "genhoi_ros", "genhoi_msgs", "test_ros_nodes", "lint"}
_RUNTIME_DIRS = ("genhoi_ros", "launch")
_TEST_FILES = ("test_launch.py", "test_ros_nodes.py", "test_ros_integration.py", "test_flake8.py",
               "test_pep257.py")


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "importorskip" and node.args:
            found.add(ast.literal_eval(node.args[0]).split(".")[0])
    return found


def _is_ros_package(name: str) -> bool:
    if name in _KNOWN_ROS or name.endswith(("_msgs", "_interfaces")):
        return True
    from ament_index_python.packages import get_packages_with_prefixes

    return name in get_packages_with_prefixes()


def _declared() -> dict[str, set[str]]:
    root = ET.parse(ROOT / "package.xml").getroot()
    tags = {"exec_depend", "depend", "test_depend"}
    declared = {tag: {e.text.strip() for e in root.iter(tag)} for tag in tags}
    return {"run": declared["exec_depend"] | declared["depend"], "test": declared["test_depend"]}


def _launched_packages() -> set[str]:
    tree = ast.parse((ROOT / "launch" / "genhoi.launch.py").read_text(encoding="utf-8"))
    return {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
            and getattr(node.func, "id", "") == "Node" for kw in node.keywords
            if kw.arg == "package" and isinstance(kw.value, ast.Constant)}


def test_every_imported_ros_package_is_declared():
    pytest.importorskip("ament_index_python")
    runtime = set().union(*(_imports(p) for d in _RUNTIME_DIRS for p in (ROOT / d).rglob("*.py")))
    tests = set().union(*(_imports(ROOT / "tests" / f) for f in _TEST_FILES)) - runtime
    runtime_ros = {m for m in runtime - _OWN - set(sys.stdlib_module_names) if _is_ros_package(m)}
    test_ros = {m for m in tests - _OWN - set(sys.stdlib_module_names) if _is_ros_package(m)}
    declared = _declared()
    assert {"rclpy", "tf2_msgs", "nav_msgs", "launch_ros"} <= runtime_ros  # the scan sees the real imports
    assert runtime_ros - declared["run"] == set(), "imported at run time but not an exec_depend"
    assert test_ros - declared["run"] - declared["test"] == set(), "imported by tests but not declared"
    assert "genhoi_msgs" in declared["run"]


def test_every_launched_package_is_declared():
    launched = _launched_packages()
    assert {"genhoi_ros", "robot_state_publisher", "rviz2"} <= launched
    optional = {"rviz2"}  # use_rviz defaults to false; documented as optional in package.xml
    assert launched - optional - {"genhoi_ros"} <= _declared()["run"]
