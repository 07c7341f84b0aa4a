"""Make the ROS 2 Jazzy PyPI wheels' exported CMake targets usable in this venv.

The wheels are built in a manylinux container, and their exported
``*__rosidl_generator_pyExport.cmake`` files name that container's Python:

    /opt/python/cp311-cp311/include/python3.11
    /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include

CMake refuses imported targets whose include directories do not exist, so any
interface package built against the wheels fails at generate time. This script
rewrites those two paths, inside the venv only, to this interpreter's headers
and this venv's numpy headers. It is idempotent (a patched file no longer
contains the container paths) and needs no root. Run it with the venv's python
after every ``pip install`` of ROS wheels (scripts/bootstrap.sh does).
"""

from __future__ import annotations

from pathlib import Path
import sys
import sysconfig

WHEEL_PREFIX = "/opt/python/cp311-cp311"
WHEEL_PY_INCLUDE = f"{WHEEL_PREFIX}/include/python3.11"
WHEEL_NUMPY_INCLUDE = f"{WHEEL_PREFIX}/lib/python3.11/site-packages/numpy/_core/include"


def main() -> int:
    import numpy  # the venv's numpy: its headers are what the extension compiles against

    py_include = Path(sysconfig.get_paths()["include"])
    np_include = Path(numpy.get_include())
    if not (py_include / "Python.h").is_file():
        sys.stderr.write(
            f"error: Python headers not found ({py_include}/Python.h).\n"
            "Install them, e.g. `apt-get install python3.11-dev`, then re-run.\n"
        )
        return 1
    share = Path(sys.prefix) / "share"
    patched = 0
    for path in share.glob("*/cmake/*Export*.cmake"):
        text = path.read_text()
        if WHEEL_PREFIX not in text:
            continue
        new = text.replace(WHEEL_NUMPY_INCLUDE, str(np_include)).replace(
            WHEEL_PY_INCLUDE, str(py_include)
        )
        if new != text:
            path.write_text(new)
            patched += 1
    if patched:
        print(f"fix_ros_wheel_cmake: patched {patched} exported CMake file(s) under {share}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
