"""The capsule body in the pictures and the RViz markers: the body MuJoCo simulates, posed by FK."""

import numpy as np
import pytest

from genhoi_core import body
from genhoi_core.body import BodySurface
from genhoi_core.errors import SequenceError
from genhoi_core.export import ros_layout
from genhoi_core.export.render import capsule_triangles, render_keyframes_png
from test_export import make_sequence


def _segment_distance(points, a, b):
    ab = b - a
    t = np.clip(((points - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[..., None] * ab), axis=-1)


def test_posed_capsules_carry_the_body_surface_points():
    # The body model's own surface points (what the networks and P_hand use) lie on these capsules.
    seq = make_sequence(12)
    surface = BodySurface(offsets=seq.rest_offsets.astype(np.float64))
    for frame in (0, 7):
        geom = ros_layout.capsule_geometry(seq, frame)
        assert geom.ends.shape == (len(body.BODY_PARTS), 2, 3) and geom.colors.shape == (len(body.BODY_PARTS), 4)
        points = surface.pose_frames(seq, [frame])[0][0]
        ends = geom.ends[surface.part]
        dist = _segment_distance(points, ends[:, 0], ends[:, 1])
        assert np.abs(dist - geom.radii[surface.part]).max() < 1e-6
    with pytest.raises(SequenceError, match="out of range"):
        ros_layout.capsule_geometry(seq, 12)


def test_capsule_triangles_are_on_the_capsule_and_wound_outward():
    ends = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0], [1.3, 0.4, 0.0]]])
    radii = np.array([0.1, 0.05])
    tri = capsule_triangles(ends, radii).reshape(2, -1, 3, 3)
    for p in range(2):
        dist = _segment_distance(tri[p].reshape(-1, 3), ends[p, 0], ends[p, 1])
        assert np.allclose(dist, radii[p], atol=1e-9)
        normals = np.cross(tri[p, :, 1] - tri[p, :, 0], tri[p, :, 2] - tri[p, :, 0])
        centroids = tri[p].mean(axis=1)
        along = np.clip((centroids - ends[p, 0]) @ (ends[p, 1] - ends[p, 0]) / np.sum((ends[p, 1] - ends[p, 0]) ** 2),
                        0.0, 1.0)
        outward = centroids - (ends[p, 0] + along[:, None] * (ends[p, 1] - ends[p, 0]))
        assert ((normals * outward).sum(axis=1) > 0).all()


def test_contact_tints_only_the_touching_part():
    colors = ros_layout.capsule_colors(np.array([1.0, 0.0, 0.5, 0.0]))
    assert np.allclose(colors[body.part_index("left_hand")], ros_layout.CONTACT_RGBA)
    assert np.allclose(colors[body.part_index("right_hand")], ros_layout.HAND_RGBA)
    half = 0.5 * np.asarray(ros_layout.BODY_RGBA) + 0.5 * np.asarray(ros_layout.CONTACT_RGBA)
    assert np.allclose(colors[body.part_index("left_foot")], half)
    assert np.allclose(colors[body.part_index("chest")], ros_layout.BODY_RGBA)


def _pixels_near(image, rgb, tol=60):
    return int((np.abs(image[..., :3].astype(int) - np.asarray(rgb) * 255).sum(-1) < tol).sum())


def test_picture_shows_a_shaded_body_and_the_contact(tmp_path):
    import imageio.v3 as iio

    seq = make_sequence(60)
    seq.object_mesh = None
    seq.contacts[:] = 0.0
    plain = iio.imread(render_keyframes_png(seq, tmp_path / "plain.png", frames=(10,), size_px=(300, 300)))
    # Skin-coloured pixels in several shades: a lit, filled body, not lines.
    skin = [_pixels_near(plain, np.asarray(ros_layout.BODY_RGBA[:3]) * s, tol=45) for s in (0.55, 0.8, 1.0)]
    assert sum(skin) > 1000 and sum(s > 50 for s in skin) >= 2
    assert _pixels_near(plain, (0.9, 0.1, 0.1), tol=90) == 0
    seq.contacts[:, 0] = 1.0
    touching = iio.imread(render_keyframes_png(seq, tmp_path / "touch.png", frames=(10,), size_px=(300, 300)))
    assert _pixels_near(touching, (0.9, 0.1, 0.1), tol=150) > 15


def test_mujoco_render_tints_the_touching_hand(tmp_path):
    import imageio.v3 as iio

    from genhoi_core.simulation import render as sim_render

    try:
        sim_render._gl_context(16, 16)[0].free()
    except RuntimeError as err:
        pytest.skip(f"no OpenGL context for MuJoCo here ({err}); the matplotlib path is tested above")
    seq = make_sequence(6)
    seq.contacts[:] = 0.0
    sim_render.render_video(seq, tmp_path / "p.gif", max_frames=2, backend="mujoco")
    plain = iio.imread(tmp_path / "p.gif", index=0)
    seq.contacts[:, 1] = 1.0
    sim_render.render_video(seq, tmp_path / "t.gif", max_frames=2, backend="mujoco")
    touching = iio.imread(tmp_path / "t.gif", index=0)
    red = (0.95, 0.10, 0.10)
    assert _pixels_near(touching, red, tol=120) > _pixels_near(plain, red, tol=120) + 10
