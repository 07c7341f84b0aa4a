"""Pictures of an HOISequence: an animated GIF (or MP4) and keyframe PNGs.

matplotlib (Agg, no display needed) draws the skeleton as bone lines and joint
dots -- wrist/hand (and ankle/toe) colours blend toward red with the contact
probability, as in the ROS markers -- the object as a shaded, decimated mesh
(at most :data:`MAX_RENDER_FACES` faces, posed per frame), and a floor grid at
z = 0. The camera is fixed for the whole clip and frames the bounding box of
everything that moves (all frames), so the action stays in view without the
camera jittering. The title is the sequence text plus the time.

Speed: one figure is built and its artists are updated per image, so 60
images of 480 x 480 px take a few seconds on one CPU core.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np

from genhoi_core import representation
from genhoi_core.errors import FileFormatError, GenHOIError
from genhoi_core.export import ros_layout

MAX_RENDER_FACES = 500  # object faces drawn per image
DEFAULT_VIEW = (18.0, -60.0)  # matplotlib (elevation, azimuth), degrees
_DPI = 100
_GRID_STEP_M = 0.5  # floor grid spacing, metres
_MARGIN_M = 0.25  # free space around the action bounds, metres
_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
_TITLE_WIDTH = 60  # characters per title line
_ZOOM = 1.2  # matplotlib's default 3D view leaves a wide empty border


def _has_object(seq) -> bool:
    return seq.object_mesh is not None and seq.metadata.get("has_object", True) is not False


class _Scene:
    """One matplotlib figure whose artists are updated frame by frame."""

    def __init__(self, seq, size_px, view, panels: int = 1):
        # A bare Figure + Agg canvas: no pyplot, so the user's backend is untouched.
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

        self.seq = seq
        width, height = size_px
        self.fig = Figure(figsize=(width * panels / _DPI, height / _DPI), dpi=_DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        self.pairs = np.asarray(ros_layout.BONES)
        self.mesh = None
        if _has_object(seq):
            self.mesh = ros_layout.decimate_mesh(seq.object_mesh.vertices, seq.object_mesh.faces, MAX_RENDER_FACES)
        lo, hi = self._bounds()
        self.axes, self.bones, self.dots, self.polys, self.labels = [], [], [], [], []
        for p in range(panels):
            ax = self.fig.add_subplot(1, panels, p + 1, projection="3d")
            ax.view_init(elev=view[0], azim=view[1])
            # Same metres-per-pixel on every axis: the box takes the shape of the bounds.
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(tuple(hi - lo), zoom=_ZOOM)
            ax.set_axis_off()
            ax.add_collection3d(Line3DCollection(self._grid(lo, hi), colors=(0.75, 0.75, 0.75, 1.0),
                                                 linewidths=0.6))
            bones = Line3DCollection(np.zeros((len(self.pairs), 2, 3)), linewidths=2.5)
            ax.add_collection3d(bones)
            dots = ax.scatter(np.zeros(24), np.zeros(24), np.zeros(24), s=14, depthshade=False)
            poly = None
            if self.mesh is not None:
                poly = Poly3DCollection(np.zeros((len(self.mesh[1]), 3, 3)), linewidths=0.0)
                ax.add_collection3d(poly)
            label = ax.text2D(0.02, 0.02, "", transform=ax.transAxes, fontsize=8)
            self.axes.append(ax)
            self.bones.append(bones)
            self.dots.append(dots)
            self.polys.append(poly)
            self.labels.append(label)
        self.fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.88, wspace=0.0)
        title = textwrap.fill(seq.text, _TITLE_WIDTH) if seq.text else ""
        self.title = self.fig.suptitle(title, fontsize=9, y=0.98)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        points = [np.asarray(self.seq.joints, np.float64).reshape(-1, 3)]
        if self.mesh is not None:
            corners = np.array(np.meshgrid(*np.stack([self.mesh[0].min(0), self.mesh[0].max(0)]).T)).reshape(3, -1).T
            points.append(self.seq.object_points_world(corners).reshape(-1, 3))
        points = np.concatenate(points)
        lo, hi = points.min(0) - _MARGIN_M, points.max(0) + _MARGIN_M
        lo[2] = min(lo[2], 0.0)  # keep the floor in view
        return lo, hi

    @staticmethod
    def _grid(lo, hi) -> np.ndarray:
        xs = np.arange(np.floor(lo[0] / _GRID_STEP_M), np.ceil(hi[0] / _GRID_STEP_M) + 1) * _GRID_STEP_M
        ys = np.arange(np.floor(lo[1] / _GRID_STEP_M), np.ceil(hi[1] / _GRID_STEP_M) + 1) * _GRID_STEP_M
        lines = [[(x, ys[0], 0.0), (x, ys[-1], 0.0)] for x in xs]
        lines += [[(xs[0], y, 0.0), (xs[-1], y, 0.0)] for y in ys]
        return np.asarray(lines)

    def draw(self, frame: int, panel: int = 0) -> None:
        seq = self.seq
        joints = np.asarray(seq.joints[frame], np.float64)
        colors = ros_layout.joint_colors(seq.contacts[frame])
        bone_colors = np.tile(np.asarray(ros_layout.BONE_RGBA), (len(self.pairs), 1))
        tinted = (colors[self.pairs[:, 1]] != np.asarray(ros_layout.JOINT_RGBA)).any(axis=1)
        bone_colors[tinted] = colors[self.pairs[tinted, 1]]
        self.bones[panel].set_segments(joints[self.pairs])
        self.bones[panel].set_color(bone_colors)
        self.dots[panel]._offsets3d = (joints[:, 0], joints[:, 1], joints[:, 2])
        self.dots[panel].set_color(colors)
        if self.polys[panel] is not None:
            vertices, faces = self.mesh
            world = vertices @ np.asarray(seq.object_rot[frame], np.float64).T + seq.object_pos[frame]
            tri = world[faces]
            normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            normals /= np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-12)
            shade = 0.45 + 0.55 * np.abs(normals @ _LIGHT)  # two-sided: winding may be inconsistent
            base = np.asarray(ros_layout.OBJECT_RGBA[:3])
            self.polys[panel].set_verts(tri)
            self.polys[panel].set_facecolor(np.concatenate([shade[:, None] * base, np.ones((len(tri), 1))], 1))
        self.labels[panel].set_text(f"t = {frame / seq.fps:5.2f} s  (frame {frame})")

    def image(self) -> np.ndarray:
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _check_size(size_px) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size_px)
    except (TypeError, ValueError):
        raise GenHOIError(f"size_px must be (width, height) in pixels, got {size_px!r}") from None
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise GenHOIError(f"size_px must be within 16..4096 pixels per side, got {size_px!r}")
    return width, height


def render_gif(seq, path: str | os.PathLike, *, fps: float | None = None, stride: int = 2,
               size_px=(480, 480), view=DEFAULT_VIEW) -> Path:
    """Render every ``stride``-th frame to an animated GIF (or MP4); returns the path.

    ``fps`` is the playback rate of the written images; by default
    ``seq.fps / stride`` (real time). A ``.mp4`` path needs the optional
    ``imageio-ffmpeg`` package and raises :class:`FileFormatError` without it;
    any other suffix is written as GIF (looping forever).
    """
    import imageio.v3 as iio

    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise GenHOIError(f"stride must be a positive int, got {stride!r}")
    size = _check_size(size_px)
    playback_fps = seq.fps / stride if fps is None else float(fps)
    if not np.isfinite(playback_fps) or playback_fps <= 0:
        raise GenHOIError(f"fps must be positive, got {fps!r}")
    path = Path(path)
    mp4 = path.suffix.lower() == ".mp4"
    if mp4:
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise FileFormatError(f"{path}: writing .mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg);"
                                  " use a .gif path instead") from None
    scene = _Scene(seq, size, view)
    images = []
    for frame in range(0, seq.num_frames, int(stride)):
        scene.draw(frame)
        images.append(scene.image())
    try:
        if mp4:
            iio.imwrite(path, np.stack(images), extension=".mp4", fps=playback_fps, codec="libx264")
        else:
            # GIF frame durations are in ms (stored as 10 ms ticks); loop=0 repeats forever.
            iio.imwrite(path, np.stack(images), extension=".gif", duration=1000.0 / playback_fps, loop=0)
    except OSError as err:
        raise FileFormatError(f"cannot write {path}: {err.strerror or err}") from None
    return path


def render_keyframes_png(seq, path: str | os.PathLike, frames=None, *, size_px=(320, 320),
                         view=DEFAULT_VIEW) -> Path:
    """A row of panels, one per frame in ``frames`` (default: the 5 GenHOI keyframes).

    The default keyframes are ``representation.keyframe_indices(T)``
    (``linspace(T/6, 5T/6, 5)``). ``size_px`` is per panel. Returns the path.
    """
    if frames is None:
        frames = representation.keyframe_indices(seq.num_frames)
    frames = [int(f) for f in frames]
    if not frames:
        raise GenHOIError("frames must name at least one frame")
    bad = [f for f in frames if not 0 <= f < seq.num_frames]
    if bad:
        raise GenHOIError(f"frames {bad} are outside [0, {seq.num_frames})")
    scene = _Scene(seq, _check_size(size_px), view, panels=len(frames))
    for panel, frame in enumerate(frames):
        scene.draw(frame, panel)
    path = Path(path)
    try:
        scene.fig.savefig(path, dpi=_DPI, format="png")
    except OSError as err:
        raise FileFormatError(f"cannot write {path}: {err.strerror or err}") from None
    return path


__all__ = ["render_gif", "render_keyframes_png", "MAX_RENDER_FACES"]
