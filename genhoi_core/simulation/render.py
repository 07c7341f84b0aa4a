"""Optional video of a checked sequence: MuJoCo offscreen render, or a matplotlib plot.

:func:`render_video` draws the capsule humanoid, the floor and the object -- the
*simulated* object when a dynamic :class:`SimTrace` is given, else the generated
trajectory -- and writes ``.gif`` (imageio + Pillow) or ``.mp4`` (needs the
``imageio-ffmpeg`` plugin, not in genhoi's requirements).

Backends, first that works: MuJoCo offscreen rendering with an EGL context, then
OSMesa (or only the one named by ``$MUJOCO_GL``); without OpenGL,
the matplotlib renderer of genhoi_core.export.render (the same capsule body and
object mesh). Both tint the hands and feet with the contact probability
(:func:`genhoi_core.export.ros_layout.capsule_colors`).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from genhoi_core import body
from genhoi_core.errors import GenHOIError
from genhoi_core.export import ros_layout
from genhoi_core.simulation import model as sim_model
from genhoi_core.rotations import matrix_to_quat_xyzw, quat_xyzw_to_wxyz

VIDEO_SUFFIXES = (".gif", ".mp4")
DEFAULT_MAX_FRAMES = 60  # longer sequences are subsampled to this many frames (software GL: ~60 ms each)


def _check_writer(path: Path) -> None:
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise GenHOIError(f"video must be .gif or .mp4, got {path.name!r}")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise GenHOIError("writing .mp4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                              "write a .gif instead") from None
    if not path.parent.exists():
        raise GenHOIError(f"cannot write {path}: folder {path.parent} does not exist")


def _frame_indices(num_frames: int, max_frames: int) -> np.ndarray:
    return np.unique(np.linspace(0, num_frames - 1, min(num_frames, max_frames)).round().astype(int))


def _gl_context(width: int, height: int):
    requested = os.environ.get("MUJOCO_GL", "").lower().strip()
    backends = [requested] if requested in ("egl", "osmesa") else ["egl", "osmesa"]
    errors = []
    for backend in backends:
        try:
            if backend == "egl":
                from mujoco.egl import GLContext
            else:
                from mujoco.osmesa import GLContext
            ctx = GLContext(width, height)
            ctx.make_current()
            return ctx, backend
        except Exception as err:  # noqa: BLE001 - missing libraries surface as many error types
            errors.append(f"{backend}: {err}")
    raise RuntimeError("; ".join(errors))


def _mujoco_frames(seq, sim, object_pos, object_quat, indices, width, height) -> list[np.ndarray]:
    ctx, _ = _gl_context(width, height)
    try:
        m, d = sim.model, sim.data
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, height)
        con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
        scene = mujoco.MjvScene(m, maxgeom=2000)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX):
            scene.flags[flag] = False  # software GL (no GPU) is several times faster without them
        cam, opt = mujoco.MjvCamera(), mujoco.MjvOption()
        cam.distance, cam.azimuth, cam.elevation = 3.2, 160.0, -15.0
        viewport = mujoco.MjrRect(0, 0, width, height)
        positions, _, quats = sim_model.human_pose_arrays(seq)
        # Capsule colours with the contact tint of the GIF and the RViz markers (the model is a private copy).
        geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, part.name) for part in body.BODY_PARTS])
        frames = []
        for t in indices:
            m.geom_rgba[geoms] = ros_layout.capsule_colors(seq.contacts[t])
            sim.set_human(positions[t], quats[t])
            sim.set_object(object_pos[t], object_quat[t])
            mujoco.mj_kinematics(m, d)
            cam.lookat[:] = [positions[t, 0, 0], positions[t, 0, 1], 0.9]
            mujoco.mjv_updateScene(m, d, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
            mujoco.mjr_render(viewport, scene, con)
            rgb = np.empty((height, width, 3), np.uint8)
            mujoco.mjr_readPixels(rgb, None, viewport, con)
            frames.append(np.flipud(rgb).copy())
        con.free()
        return frames
    finally:
        ctx.free()


def render_video(seq, path, *, trace=None, mesh=None, width: int = 320, height: int = 240,
                 max_frames: int = DEFAULT_MAX_FRAMES, backend: str = "auto") -> str:
    """Write a video of ``seq`` to ``path`` (.gif or .mp4); returns the backend used.

    ``trace``: a :class:`SimTrace` from ``check_plausibility_with_trace``; with a
    dynamic trace the simulated object is drawn. ``backend``: "auto", "mujoco" or
    "matplotlib".
    """
    import imageio.v2 as imageio

    path = Path(path)
    _check_writer(path)
    if backend not in ("auto", "mujoco", "matplotlib"):
        raise GenHOIError(f"backend must be auto, mujoco or matplotlib, got {backend!r}")
    if trace is not None and trace.sim_object_pos_m is not None:
        object_pos, object_rot = trace.sim_object_pos_m, trace.sim_object_rot
    else:
        object_pos, object_rot = np.asarray(seq.object_pos, np.float64), np.asarray(seq.object_rot, np.float64)
    indices = _frame_indices(seq.num_frames, max_frames)
    sim = sim_model.build_model(seq, mesh=mesh)
    used = backend
    frames = None
    if backend in ("auto", "mujoco"):
        try:
            object_quat = np.ascontiguousarray(quat_xyzw_to_wxyz(matrix_to_quat_xyzw(object_rot)))
            frames = _mujoco_frames(seq, sim, object_pos, object_quat, indices, width, height)
            used = "mujoco"
        except Exception as err:  # noqa: BLE001 - no OpenGL: fall back
            if backend == "mujoco":
                raise GenHOIError(f"MuJoCo offscreen rendering is not available here: {err}") from None
            warnings.warn(f"MuJoCo offscreen rendering unavailable ({err}); drawing with matplotlib",
                          RuntimeWarning, stacklevel=2)
    if frames is None:
        # The project's one matplotlib renderer, shown the simulated object trajectory.
        from genhoi_core.export.render import render_gif

        shown = replace(seq, object_pos=object_pos, object_rot=object_rot, metadata=dict(seq.metadata))
        render_gif(shown, path, stride=max(1, seq.num_frames // len(indices)), size_px=(width, height))
        return "matplotlib"
    fps = seq.fps * len(indices) / seq.num_frames
    try:
        if path.suffix.lower() == ".gif":
            imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)  # ms per frame
        else:
            imageio.mimsave(path, frames, fps=fps)
    except OSError as err:
        raise GenHOIError(f"cannot write {path}: {err}") from None
    return used
