# SPDX-License-Identifier: Apache-2.0
"""The files the ROS lint tests (test_flake8.py, test_pep257.py) check.

The ROS layer, its launch file, scripts, setup.py, the ROS tests and the
ROS-free URDF kinematics are clean under ament_flake8/ament_pep257 with
tests/lint/ament_flake8.ini; the rest of genhoi_core is not linted yet (see
docs/ros.md, "Release readiness").
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINTED = ["genhoi_ros", "launch", "scripts", "setup.py", "genhoi_core/export/urdf_tf.py", "tests/lint",
          "tests/test_flake8.py", "tests/test_pep257.py", "tests/test_launch.py", "tests/test_ros_nodes.py",
          "tests/test_ros_integration.py", "tests/test_ros_package.py"]
FLAKE8_CONFIG = ROOT / "tests" / "lint" / "ament_flake8.ini"
# D213 (summary on the second line) contradicts D212, which ament_pep257 ignores by default:
# genhoi docstrings start on the first line, as ament_flake8's pydocstyle settings expect.
# D406/D407/D413 are numpy-style section rules; genhoi writes Google-style "Args:" sections.
PEP257_EXTRA_IGNORES = ["D213", "D406", "D407", "D413"]


def linted_paths() -> list[str]:
    return [str(ROOT / path) for path in LINTED]
