"""Installs genhoi_core (ROS-free library) and genhoi_ros (ROS 2 nodes) as one
ament_python package named genhoi_ros. See README.md for the two ways to build
(scripts/bootstrap.sh into .venv, or colcon on a ROS 2 Jazzy install)."""

from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "genhoi_ros"
ROOT = Path(__file__).resolve().parent


def tree(folder: str, pattern: str = "**/*") -> list[tuple[str, list[str]]]:
    """data_files entries installing folder/<pattern> under share/<PACKAGE>/, keeping
    sub-folders; [] when the folder is missing or empty (globs tolerate empty dirs)."""
    grouped: dict[str, list[str]] = {}
    for path in sorted(glob(f"{folder}/{pattern}", root_dir=ROOT, recursive=True)):
        if (ROOT / path).is_file() and "__pycache__" not in path:
            grouped.setdefault(str(Path(path).parent), []).append(path)
    return [(f"share/{PACKAGE}/{parent}", paths) for parent, paths in grouped.items()]


def asset_globs() -> list[str]:
    """package_data patterns for every file under genhoi_core/assets/ (any depth)."""
    assets = ROOT / "genhoi_core" / "assets"
    dirs = [assets, *sorted(d for d in assets.rglob("*") if d.is_dir())] if assets.is_dir() else []
    return [f"{d.relative_to(ROOT / 'genhoi_core').as_posix()}/*" for d in dirs]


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
    package_data={"genhoi_core": ["weights/*.npz", "weights/*/*.safetensors", "weights/*/*.json", *asset_globs()]},
    include_package_data=False,
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="genhoi maintainers",
    maintainer_email="genhoi-maintainers@example.com",
    description="Text + object mesh -> 4D human-object interaction (GenHOI), with ROS 2 nodes.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "genhoi = genhoi_core.cli:main",
            "generator = genhoi_ros.generator_node:main",
            "replay = genhoi_ros.replay_node:main",
        ],
        # `genhoi` subcommands contributed by other packages (genhoi_core never imports ROS).
        "genhoi.cli": ["bringup = genhoi_ros.cli:add_parser"],
    },
)
