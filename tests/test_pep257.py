# SPDX-License-Identifier: Apache-2.0
"""ament_pep257 over the linted scope (tests/lint/scope.py), as the ROS buildfarm runs it."""

import pytest

ament_pep257_main = pytest.importorskip("ament_pep257.main", reason="ament_pep257 is not installed")

from lint.scope import linted_paths, PEP257_EXTRA_IGNORES  # noqa: E402, I100

# the "ament" convention's ignore list (ament_pep257's default) plus the project's extra ones
IGNORES = [*ament_pep257_main._ament_ignore, *PEP257_EXTRA_IGNORES]


@pytest.mark.pep257
def test_pep257():
    rc = ament_pep257_main.main(argv=[*linted_paths(), "--ignore", *IGNORES])
    assert rc == 0, "Found code style errors / warnings (printed above)"
