# SPDX-License-Identifier: Apache-2.0
"""ament_flake8 over the linted scope (tests/lint/scope.py), as the ROS buildfarm runs it."""

import pytest

ament_flake8_main = pytest.importorskip("ament_flake8.main", reason="ament_flake8 is not installed")

from lint.scope import FLAKE8_CONFIG, linted_paths  # noqa: E402, I100


@pytest.mark.flake8
def test_flake8():
    rc, errors = ament_flake8_main.main_with_errors(argv=["--config", str(FLAKE8_CONFIG), *linted_paths()])
    assert rc == 0, f"Found {len(errors)} code style errors / warnings:\n" + "\n".join(errors)
