"""Pictures of an HOISequence: an animated GIF (or MP4) and keyframe PNGs.

matplotlib (Agg, no display needed) draws the **capsule body that the MuJoCo
check simulates** (:mod:`genhoi_core.body`, posed by forward kinematics of the
sequence's 6D rotations; geometry from :func:`ros_layout.capsule_geometry`, the
same as the RViz markers), shaded by one light, with the hands and feet blended
toward red with their contact probability. The object is a shaded, decimated
mesh (at most :data:`MAX_RENDER_FACES` faces, posed per frame) whose faces near
a hand in contact glow red too, over a floor grid at z = 0. Body and object
faces are depth-sorted together (one polygon collection), and body faces turned
away from the camera are culled. The camera is fixed for the whole clip and
frames the bounding box of everything that moves (all frames), so the action
stays in view without the camera jittering. The title is the sequence text plus
the time.

MuJoCo's own offscreen renderer (an EGL or OSMesa OpenGL context) draws the
same capsules in :func:`genhoi_core.simulation.render.render_video`; this module
is the path that needs no OpenGL.

Speed: one figure is built and its artists are updated per image.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np

from genhoi_core import representation
from genhoi_core.errors import FileFormatError, GenHOIError
from genhoi_core.export import ros_layout
from genhoi_core.geometry.support import SupportBox

MAX_RENDER_FACES = 500  # object faces drawn per image
DEFAULT_VIEW = (18.0, -60.0)  # matplotlib (elevation, azimuth), degrees
_DPI = 100
_GRID_STEP_M = 0.5  # floor grid spacing, metres
# The 12 triangles of a box, as indices into its corners ordered by (x, y, z) sign bits.
_BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                       [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
_MARGIN_M = 0.25  # free space around the action bounds, metres
_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
_AMBIENT = 0.35  # unlit share of a face's colour (unitless)
_TITLE_WIDTH = 60  # characters per title line
_ZOOM = 1.2  # matplotlib's default 3D view leaves a wide empty border
_CAPSULE_AROUND = 10  # polygon sides around each capsule
_CAPSULE_CAP_RINGS = 3  # latitude rings per hemispherical cap
_CONTACT_GLOW_M = 0.10  # object faces this close to a hand in contact are tinted (metres)
_CONTACT_ON = 0.5  # a hand counts as in contact above this probability


def _has_object(seq) -> bool:
    return seq.object_mesh is not None and seq.metadata.get("has_object", True) is not False


def _render_mesh(mesh) -> tuple[np.ndarray, np.ndarray]:
    """The object mesh to draw: at most MAX_RENDER_FACES faces, and coarse meshes subdivided.

    A box has 12 triangles; split finer, a hand's contact glow marks a patch of a
    side instead of a whole half side.
    """
    import trimesh

    vertices, faces = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces)
    while len(faces) * 4 <= MAX_RENDER_FACES:
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return ros_layout.decimate_mesh(vertices, faces, MAX_RENDER_FACES)


def _capsule_template(around: int = _CAPSULE_AROUND, cap_rings: int = _CAPSULE_CAP_RINGS):
    """Unit-capsule rings and outward-wound triangles shared by every capsule.

    Returns ``(end, sin_phi, cos_phi, cos_theta, sin_theta, faces)``: ring ``k``
    sits at capsule end ``end[k]`` (0 = start, 1 = end) and latitude ``phi``;
    vertex ``(k, j)`` is ``end + r (sin phi d + cos phi (cos theta u + sin theta v))``
    and has flat index ``k * around + j``.
    """
    phis = np.concatenate([np.linspace(-np.pi / 2, 0.0, cap_rings + 1), np.linspace(0.0, np.pi / 2, cap_rings + 1)])
    end = np.repeat([0, 1], cap_rings + 1)
    theta = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    rings = len(phis)
    faces = []
    for k in range(rings - 1):
        for j in range(around):
            a, b = k * around + j, k * around + (j + 1) % around
            c, d = (k + 1) * around + (j + 1) % around, (k + 1) * around + j
            if k < rings - 2:  # the last ring is the top pole: only one triangle per quad is real
                faces.append((a, c, d))
            if k > 0:  # the first ring is the bottom pole
                faces.append((a, b, c))
    return end, np.sin(phis), np.cos(phis), np.cos(theta), np.sin(theta), np.asarray(faces)


_TEMPLATE = _capsule_template()


def capsule_triangles(ends: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(P * F, 3, 3) outward-wound triangles of P capsules given (P, 2, 3) ends and (P,) radii."""
    end, sin_phi, cos_phi, cos_t, sin_t, faces = _TEMPLATE
    axis = ends[:, 1] - ends[:, 0]
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    d = np.where(length > 1e-9, axis / np.maximum(length, 1e-12), (0.0, 0.0, 1.0))
    helper = np.where(np.abs(d[:, :1]) < 0.9, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    u = np.cross(d, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    radial = cos_t[:, None, None] * u[None] + sin_t[:, None, None] * v[None]  # (A, P, 3)
    centre = ends[:, end]  # (P, K, 3)
    offset = sin_phi[None, :, None, None] * d[:, None, None] + cos_phi[None, :, None, None] * radial.transpose(1, 0, 2)[:, None]
    vertices = centre[:, :, None] + radii[:, None, None, None] * offset  # (P, K, A, 3)
    flat = vertices.reshape(len(ends), -1, 3)
    return flat[:, faces].reshape(-1, 3, 3)


def _face_normals(tri: np.ndarray) -> np.ndarray:
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return normals / np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-12)


def _eye_direction(view) -> np.ndarray:
    """Unit vector from the scene toward matplotlib's camera at (elevation, azimuth) in degrees."""
    elev, azim = np.radians(view[0]), np.radians(view[1])
    return np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])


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
        self.eye = _eye_direction(view)
        # Key light from above and slightly in front of the camera, so the lit side faces the viewer.
        key = self.eye + np.array([0.0, 0.0, 1.5])
        self.body_light = key / np.linalg.norm(key)
        self.faces_per_part = len(_TEMPLATE[-1])
        self.mesh = _render_mesh(seq.object_mesh) if _has_object(seq) else None
        self.support = self._support_faces(SupportBox.of(seq))
        self.all_ends = ros_layout.capsule_ends_world(seq, np.arange(seq.num_frames))
        lo, hi = self._bounds()
        self.axes, self.polys, self.labels = [], [], []
        for p in range(panels):
            ax = self.fig.add_subplot(1, panels, p + 1, projection="3d")
            ax.view_init(elev=view[0], azim=view[1])
            # Same metres-per-pixel on every axis: the box takes the shape of the bounds.
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(tuple(hi - lo), zoom=_ZOOM)
            ax.set_axis_off()
            ax.computed_zorder = False  # the floor grid is always behind the body and the object
            ax.add_collection3d(Line3DCollection(self._grid(lo, hi), colors=(0.75, 0.75, 0.75, 1.0),
                                                 linewidths=0.6, zorder=0))
            # Body and object in ONE collection, so their faces are depth-sorted against each other.
            poly = Poly3DCollection(np.zeros((1, 3, 3)), linewidths=0.0, zorder=1)
            ax.add_collection3d(poly)
            label = ax.text2D(0.02, 0.02, "", transform=ax.transAxes, fontsize=8)
            self.axes.append(ax)
            self.polys.append(poly)
            self.labels.append(label)
        self.fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.88, wspace=0.0)
        title = textwrap.fill(seq.text, _TITLE_WIDTH) if seq.text else ""
        self.title = self.fig.suptitle(title, fontsize=9, y=0.98)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        radius = float(ros_layout.capsule_geometry(self.seq, 0).radii.max())
        points = [self.all_ends.reshape(-1, 3) - radius, self.all_ends.reshape(-1, 3) + radius]
        if self.mesh is not None:
            corners = np.array(np.meshgrid(*np.stack([self.mesh[0].min(0), self.mesh[0].max(0)]).T)).reshape(3, -1).T
            points.append(self.seq.object_points_world(corners).reshape(-1, 3))
        if self.support is not None:
            points.append(self.support[0].reshape(-1, 3))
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

    @staticmethod
    def _support_faces(support) -> tuple[np.ndarray, np.ndarray] | None:
        """The support box's 12 triangles and their shaded colours (it stands still), or None."""
        if support is None:
            return None
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
        corners = support.center + signs * support.half_extents
        tri = corners[_BOX_FACES]
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.abs(_face_normals(tri) @ _LIGHT)
        rgb = shade[:, None] * np.asarray(ros_layout.SUPPORT_RGBA[:3])
        return tri, np.concatenate([rgb, np.ones((len(tri), 1))], axis=1)

    def _body(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        geom = ros_layout.capsule_geometry(self.seq, frame)
        tri = capsule_triangles(self.all_ends[frame], geom.radii)
        normals = _face_normals(tri)
        front = normals @ self.eye > 0.0  # closed convex capsules: back faces are hidden anyway
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.clip(normals @ self.body_light, 0.0, 1.0)
        base = np.repeat(geom.colors[:, :3], self.faces_per_part, axis=0)
        colors = np.concatenate([shade[:, None] * base, np.ones((len(tri), 1))], axis=1)
        return tri[front], colors[front]

    def _object(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        seq = self.seq
        vertices, faces = self.mesh
        world = vertices @ np.asarray(seq.object_rot[frame], np.float64).T + seq.object_pos[frame]
        tri = world[faces]
        normals = _face_normals(tri)
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.abs(normals @ _LIGHT)  # two-sided: winding may be inconsistent
        rgb = np.tile(np.asarray(ros_layout.OBJECT_RGBA[:3]), (len(tri), 1))
        centroids = tri.mean(axis=1)
        for channel, hand in enumerate(ros_layout.CONTACT_JOINTS[:2]):
            prob = float(seq.contacts[frame, channel])
            if prob > _CONTACT_ON:
                near = np.linalg.norm(centroids - seq.joints[frame, hand[1]], axis=1) < _CONTACT_GLOW_M
                rgb[near] = (1.0 - prob) * rgb[near] + prob * np.asarray(ros_layout.CONTACT_RGBA[:3])
        return tri, np.concatenate([shade[:, None] * rgb, np.ones((len(tri), 1))], axis=1)

    def draw(self, frame: int, panel: int = 0) -> None:
        tri, colors = self._body(frame)
        if self.mesh is not None:
            obj_tri, obj_colors = self._object(frame)
            tri, colors = np.concatenate([tri, obj_tri]), np.concatenate([colors, obj_colors])
        if self.support is not None:
            tri, colors = np.concatenate([tri, self.support[0]]), np.concatenate([colors, self.support[1]])
        self.polys[panel].set_verts(tri)
        self.polys[panel].set_facecolor(colors)
        self.labels[panel].set_text(f"t = {frame / self.seq.fps:5.2f} s  (frame {frame})")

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


__all__ = ["render_gif", "render_keyframes_png", "capsule_triangles", "MAX_RENDER_FACES"]
