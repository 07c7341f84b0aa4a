#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Create or update the project venv so that `make test` / `make demo` work.
#
#   scripts/bootstrap.sh [--force]
#
# Steps (each idempotent):
#   1. system tools: cmake, a C/C++ compiler, make, python3.11 + venv + headers
#      (installed with apt-get when missing and running as root; GENHOI_NO_APT=1 stops that);
#   2. $VENV (default .venv) with python3.11;
#   3. torch from requirements.txt alone first (the CPU build where a local wheel is
#      offered), then all of requirements.txt, so nothing can replace torch;
#   4. `pip install -e .` (editable, --no-deps): genhoi_core + genhoi_ros and the
#      `genhoi`, `generator`, `replay` commands in $VENV/bin;
#   5. patches the ROS wheels' exported CMake files (scripts/fix_ros_wheel_cmake.py);
#   6. builds the genhoi_msgs interface package (msg/) with plain CMake into $VENV
#      (build dir build/genhoi_msgs), where the wheels' loader finds its libraries,
#      and tf2_msgs (interfaces/tf2_msgs, TFMessage only) the same way when the
#      wheels do not provide it;
#   7. links genhoi_ros's share/ files into $VENV, links the node executables into
#      $VENV/lib/genhoi_ros/ (where launch_ros looks for an ament_python package's
#      executables) and makes AMENT_PREFIX_PATH default to $VENV, so ament_index
#      lookups and `ros2 launch`-style starts work in the venv as in a colcon install;
#   8. a smoke import, then a stamp file.
# A stamp keyed on the sha256 of every input (requirements, msg/, setup files, these
# scripts, which top-level packages and share folders exist) makes a re-run with nothing changed a no-op that takes well under a second.
#
# Environment: VENV (venv path), PYTHON (interpreter used to create it, default
# python3.11), GENHOI_MSGS_BUILD_DIR, GENHOI_NO_APT.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# Relative paths are taken from the caller's directory (make runs in the repo root).
VENV="$(realpath -m -- "${VENV:-$ROOT/.venv}")"
PYTHON="${PYTHON:-python3.11}"
BUILD_DIR="$(realpath -m -- "${GENHOI_MSGS_BUILD_DIR:-$ROOT/build/genhoi_msgs}")"
STAMP="$VENV/.genhoi-bootstrap.sha256"
FORCE=0
[[ "${1:-}" == "--force" ]] && FORCE=1

log() { printf '[bootstrap] %s\n' "$*" >&2; }
die() { printf '[bootstrap] error: %s\n' "$*" >&2; exit 1; }

cd "$ROOT"

inputs_hash() {
    {
        printf 'venv=%s\n' "$VENV"
        local inputs=() path
        for path in requirements.txt setup.py setup.cfg package.xml resource msg interfaces \
            scripts/bootstrap.sh scripts/fix_ros_wheel_cmake.py; do
            if [[ -e "$path" ]]; then inputs+=("$path"); fi
        done
        find "${inputs[@]}" -type f ! -name '*.pyc' -print0 | sort -z | xargs -0 -r sha256sum
        # the editable install maps top-level packages: adding one needs a re-install
        ls -1d -- */__init__.py 2>/dev/null || true
        # share/genhoi_ros links these folders (their contents stay live): only existence matters
        ls -1d -- launch config sim 2>/dev/null || true
    } | sha256sum | cut -d' ' -f1
}

installed() {
    [[ -x "$VENV/bin/python" && -x "$VENV/bin/genhoi" && -f "$VENV/share/genhoi_msgs/package.xml" &&
        -f "$VENV/share/tf2_msgs/package.xml" && -x "$VENV/lib/genhoi_ros/generator" ]] &&
        compgen -G "$VENV/lib/python3.*/site-packages/genhoi_msgs/msg/__init__.py" >/dev/null
}

# One bootstrap at a time per build dir (parallel `make test` runs share the venv).
mkdir -p "$(dirname "$BUILD_DIR")"
if command -v flock >/dev/null; then
    exec 9>"$(dirname "$BUILD_DIR")/.bootstrap.lock"
    flock 9
fi

WANT="$(inputs_hash)"
if [[ $FORCE == 0 && -f "$STAMP" && "$(cat "$STAMP")" == "$WANT" ]] && installed; then
    log "up to date ($VENV)"
    exit 0
fi
START=$SECONDS

# --- 1. system tools -----------------------------------------------------------
missing=()
command -v cmake >/dev/null || missing+=(cmake)
command -v c++ >/dev/null || missing+=(g++)
command -v cc >/dev/null || missing+=(gcc)
command -v make >/dev/null || missing+=(make)
if [[ ! -x "$VENV/bin/python" ]]; then
    command -v "$PYTHON" >/dev/null || missing+=(python3.11 python3.11-venv python3.11-dev)
fi
if [[ ${#missing[@]} -eq 0 ]]; then
    # Python.h of the interpreter the venv uses (the rosidl Python bindings compile against it)
    py="$PYTHON"; [[ -x "$VENV/bin/python" ]] && py="$VENV/bin/python"
    "$py" -c 'import pathlib, sys, sysconfig
sys.exit(not (pathlib.Path(sysconfig.get_paths()["include"]) / "Python.h").is_file())' ||
        missing+=(python3.11-dev)
fi
if [[ ${#missing[@]} -gt 0 ]]; then
    if [[ $(id -u) == 0 && -z "${GENHOI_NO_APT:-}" ]] && command -v apt-get >/dev/null; then
        log "installing system packages: ${missing[*]}"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    else
        die "missing system packages: ${missing[*]} (install them, e.g. sudo apt-get install ${missing[*]})"
    fi
fi

# --- 2. venv ---------------------------------------------------------------------
if [[ ! -x "$VENV/bin/python" ]]; then
    log "creating $VENV with $PYTHON"
    "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' ||
    die "$VENV uses Python $("$VENV/bin/python" -c 'import sys; print(sys.version.split()[0])'); the ROS 2 wheels need 3.11 (remove $VENV and set PYTHON)"
pip_install() {
    # pip's own warnings about this machine's file:// mirror pages it lacks are noise here
    "$VENV/bin/python" -m pip --disable-pip-version-check --quiet install "$@" 2>&1 |
        { grep -v -E "^WARNING: Location 'file://.*' is ignored" || true; }
}

# --- 3. requirements ---------------------------------------------------------------
torch_req="$(grep -E '^torch==' requirements.txt)" || die "requirements.txt has no torch== pin"
log "pip: $torch_req"
pip_install "$torch_req"
log "pip: requirements.txt"
pip_install -r requirements.txt

# --- 4. the project itself, editable -------------------------------------------------
log "pip: install -e . (genhoi_core, genhoi_ros, console scripts)"
pip_install --no-deps --no-build-isolation -e "$ROOT"

# --- 5. + 6. genhoi_msgs ---------------------------------------------------------------
"$VENV/bin/python" scripts/fix_ros_wheel_cmake.py
build_interfaces() {  # build_interfaces SOURCE_DIR BUILD_DIR NAME
    local src="$1" dir="$2" name="$3" log
    if [[ -f "$dir/CMakeCache.txt" ]] && ! grep -qxF "CMAKE_INSTALL_PREFIX:PATH=$VENV" "$dir/CMakeCache.txt"; then
        log "build dir $dir was configured for another venv: starting it afresh"
        rm -rf "$dir"
    fi
    mkdir -p "$dir"
    log="$dir/bootstrap.log"
    log "building $name (log: ${log#"$ROOT"/})"
    if ! (
        export PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
        cmake -S "$src" -B "$dir" \
            -DCMAKE_INSTALL_PREFIX="$VENV" \
            -DCMAKE_BUILD_TYPE=Release \
            -DBUILD_TESTING=OFF \
            -DPython3_EXECUTABLE="$VENV/bin/python" &&
            cmake --build "$dir" --parallel "$(nproc)" &&
            cmake --install "$dir"
    ) >"$log" 2>&1; then
        tail -n 40 "$log" >&2
        die "$name build failed (full log: $log)"
    fi
}
# tf2_msgs first: not in the wheels, so the stand-in (interfaces/tf2_msgs) is built
# unless a real one is importable (a venv on top of a normal ROS 2 install).
TF2_BUILD_DIR="$(dirname "$BUILD_DIR")/tf2_msgs"
if [[ -f "$VENV/share/tf2_msgs/package.xml" ]] && grep -q "Stand-in for the tf2_msgs" "$VENV/share/tf2_msgs/package.xml"; then
    build_interfaces interfaces/tf2_msgs "$TF2_BUILD_DIR" tf2_msgs  # ours: rebuild, inputs may have changed
elif ! "$VENV/bin/python" -c 'import tf2_msgs.msg' >/dev/null 2>&1; then
    build_interfaces interfaces/tf2_msgs "$TF2_BUILD_DIR" tf2_msgs
fi
build_interfaces msg "$BUILD_DIR" genhoi_msgs

# --- 7. ament index entries for genhoi_ros, live-linked to the source tree -------------
share="$VENV/share/genhoi_ros"
mkdir -p "$share" "$VENV/share/ament_index/resource_index/packages"
: >"$VENV/share/ament_index/resource_index/packages/genhoi_ros"
for item in package.xml launch config sim; do
    rm -rf "${share:?}/$item"
    [[ -e "$ROOT/$item" ]] && ln -s "$ROOT/$item" "$share/$item"
done
# launch_ros runs an ament_python package's executables from <prefix>/lib/<package>/
mkdir -p "$VENV/lib/genhoi_ros"
for exe in generator replay; do
    ln -sfn "../../bin/$exe" "$VENV/lib/genhoi_ros/$exe"
done
site="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
# Sorted before ros_wheels_bootstrapper.pth, which re-executes python with this environment.
echo "import os, sys; os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)" >"$site/genhoi_ament_prefix.pth"

# --- 8. smoke test and stamp -------------------------------------------------------------
env -u LD_LIBRARY_PATH -u AMENT_PREFIX_PATH -u _ROS_WHEELS_BOOTSTRAP_COMPLETE "$VENV/bin/python" -c '
import genhoi_msgs.msg, genhoi_msgs.action, genhoi_msgs.srv, tf2_msgs.msg, rclpy, torch
from ament_index_python.packages import get_package_share_directory
get_package_share_directory("genhoi_msgs"); get_package_share_directory("genhoi_ros")
' || die "smoke import of genhoi_msgs / rclpy failed in $VENV"
echo "$WANT" >"$STAMP"
log "done in $((SECONDS - START)) s ($VENV; torch $("$VENV/bin/python" -c 'import torch; print(torch.__version__)'))"
