# SPDX-License-Identifier: Apache-2.0
"""Install genhoi_core (ROS-free library) and genhoi_ros (ROS 2 nodes) as one package.

The ament_python package is named genhoi_ros. See README.md for the two ways to
build (scripts/bootstrap.sh into .venv, or colcon on a ROS 2 Jazzy install).

Python: tested on 3.11 only (the ROS 2 Jazzy PyPI wheels are built for it);
python_requires is >=3.10 because the code uses 3.10 library features (e.g.
``dataclass(kw_only=True)`` in genhoi_core.models.text_motion). Python 3.9, RHEL 9's
default interpreter, is NOT supported; this file itself keeps to 3.9 syntax so
pip there prints the python_requires refusal instead of a SyntaxError.
"""

from pathlib import Path
from typing import Dict, List, Tuple

from setuptools import find_packages, setup

PACKAGE = "genhoi_ros"
ROOT = Path(__file__).resolve().parent


def tree(folder: str, pattern: str = "**/*") -> List[Tuple[str, List[str]]]:
    """Return data_files entries installing folder/<pattern> under share/<PACKAGE>/.

    Sub-folders are kept; [] when the folder is missing or empty.
    """
    grouped: Dict[str, List[str]] = {}
    for full in sorted(ROOT.glob(f"{folder}/{pattern}")):  # Path.glob: glob(root_dir=) needs 3.10
        path = full.relative_to(ROOT).as_posix()
        if full.is_file() and "__pycache__" not in path:
            grouped.setdefault(str(Path(path).parent), []).append(path)
    return [(f"share/{PACKAGE}/{parent}", paths) for parent, paths in grouped.items()]


def asset_globs() -> List[str]:
    """package_data patterns for every file under genhoi_core/assets/ (any depth)."""
    assets = ROOT / "genhoi_core" / "assets"
    dirs = [assets, *sorted(d for d in assets.rglob("*") if d.is_dir())] if assets.is_dir() else []
    return [f"{d.relative_to(ROOT / 'genhoi_core').as_posix()}/*" for d in dirs]


def weight_globs() -> List[str]:
    """Return package_data patterns for every shipped weight file under genhoi_core/weights/.

    Any depth: the ablation checkpoints sit one level deeper than the main ones.
    """
    weights = ROOT / "genhoi_core" / "weights"
    dirs = [weights, *sorted(d for d in weights.rglob("*") if d.is_dir())] if weights.is_dir() else []
    return [f"{d.relative_to(ROOT / 'genhoi_core').as_posix()}/*" for d in dirs if "__pycache__" not in d.parts]


data_files = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
    *tree("launch", "*.py"),
    *tree("config"),
    *tree("sim"),  # MJCF / URDF / rviz assets
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["genhoi_core", "genhoi_core.*", "genhoi_ros", "genhoi_ros.*"]),
    package_data={"genhoi_core": [*weight_globs(), *asset_globs()]},
    include_package_data=False,
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="genhoi maintainers",
    maintainer_email="maintainers@users.noreply.genhoi.example",
    description="Text + object mesh -> 4D human-object interaction (GenHOI), with ROS 2 nodes.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "genhoi = genhoi_core.cli:console_main",
            "generator = genhoi_ros.generator_node:main",
            "replay = genhoi_ros.replay_node:main",
        ],
        # `genhoi` subcommands contributed by other packages (genhoi_core never imports ROS).
        "genhoi.cli": ["bringup = genhoi_ros.cli:add_parser"],
    },
)
