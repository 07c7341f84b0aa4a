"""The raised support surface: its box, the MuJoCo scene and check, finishing's placement, the pictures."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from genhoi_core.data.generator import generate_sequence
from genhoi_core.errors import SequenceError
from genhoi_core.geometry.support import SupportBox
from genhoi_core.metrics.compliance import lowest_point, text_compliance
from genhoi_core.simulation import check_plausibility
from genhoi_core.simulation import model as sim_model
from genhoi_core.stages.finishing import finish
from genhoi_core.stages.placing import PlacingError

# A seen-split place_at_height seed whose hands let go early (last held frame 87): the object then rests
# on the support for 32 frames, longer than the check's 10-frame floating limit.
_EARLY_RELEASE_SEED = 601


def _without_support(seq):
    meta = dict(seq.metadata)
    meta.pop("support", None)
    return dataclasses.replace(seq, metadata=meta)


@pytest.fixture(scope="module")
def placed_truth():
    return generate_sequence(_EARLY_RELEASE_SEED, interaction="place_at_height", split="seen")


def test_a_support_box_stands_on_the_floor_under_a_footprint():
    box = SupportBox.under(np.array([[0.0, 0.0], [0.4, 0.2]]), 0.5, 0.05)
    np.testing.assert_allclose(box.center, [0.2, 0.1, 0.25])
    np.testing.assert_allclose(box.half_extents, [0.25, 0.15, 0.25])
    assert box.top_m == pytest.approx(0.5)
    np.testing.assert_allclose(box.signed_distance(np.array([[0.2, 0.1, 0.6], [0.2, 0.1, 0.45], [0.75, 0.1, 0.25]])),
                               [0.1, -0.05, 0.3], atol=1e-12)
    np.testing.assert_allclose(box.height_above_top(np.array([[0.2, 0.1, 0.62], [2.0, 0.0, 0.5]])), [0.12, np.inf])
    again = SupportBox.of({"support": box.to_metadata()})
    np.testing.assert_allclose(again.center, box.center)
    np.testing.assert_allclose(again.half_extents, box.half_extents)
    assert SupportBox.of({}) is None


@pytest.mark.parametrize("entry, match", [
    ({"center": [0, 0, 0.3]}, "center"),
    ({"center": [0, 0, 0.3], "half_extents": [0.2, 0.2]}, "3-vector"),
    ({"center": [0, 0, 0.5], "half_extents": [0.2, 0.2, 0.3]}, "on the floor"),
    ({"center": [0, 0, 0.3], "half_extents": [0.2, -0.2, 0.3]}, "half extents"),
    ({"center": [0, 0, float("nan")], "half_extents": [0.2, 0.2, 0.3]}, "finite"),
    ({"center": [0, 0, 2.0], "half_extents": [0.2, 0.2, 2.0]}, "height"),
])
def test_a_malformed_support_is_refused_with_its_reason(entry, match):
    with pytest.raises(SequenceError, match=match):
        SupportBox.of({"support": entry})


def test_the_scene_models_the_support_and_the_object_rests_on_it(placed_truth):
    """Without the box in the scene, the object let go up on the shelf floats and falls: the check fails it.
    With the box, MuJoCo holds it up and the check passes it."""
    support = SupportBox.of(placed_truth)
    sim = sim_model.build_model(placed_truth)
    geom = sim.model.geom(sim_model.SUPPORT_GEOM)
    np.testing.assert_allclose(geom.size, support.half_extents)
    np.testing.assert_allclose(sim.model.geom_pos[geom.id], support.center)
    with_box = check_plausibility(placed_truth)
    assert with_box.plausible, with_box.reasons
    assert with_box.object_support_penetration_max_cm < 0.5 and with_box.body_support_penetration_max_cm < 2.0
    without = check_plausibility(_without_support(placed_truth))
    assert not without.plausible
    assert any("floats" in r for r in without.reasons)


def test_the_check_sees_the_object_and_the_body_inside_the_support(placed_truth):
    support = SupportBox.of(placed_truth)
    raised = dict(placed_truth.metadata, support=SupportBox(  # its top 6 cm above where the object rests
        support.center + [0, 0, 0.03], support.half_extents + [0, 0, 0.03]).to_metadata())
    report = check_plausibility(dataclasses.replace(placed_truth, metadata=raised), dynamic=False)
    # cm: depth is the distance to the nearest face, here the side a few cm past the footprint
    assert 2.5 < report.object_support_penetration_max_cm <= 6.0 + 0.3
    assert any("into the support" in r for r in report.reasons)
    pelvis = placed_truth.root_pos[0]
    under_body = dict(placed_truth.metadata, support=SupportBox(np.array([pelvis[0], pelvis[1], 0.3]),
                                                                np.array([0.3, 0.3, 0.3])).to_metadata())
    report = check_plausibility(dataclasses.replace(placed_truth, metadata=under_body), dynamic=False)
    assert report.body_support_penetration_max_cm > 10.0
    assert any("body runs into the support" in r for r in report.reasons)


def test_finishing_sets_the_object_on_a_support_of_the_asked_height(placed_truth):
    """ContactDM's output has no support: told the type, finishing sets the lifted object down on a box of
    the asked height under it, lets go, and the body and hands keep out of the box; the check passes it,
    and fails it once the box is taken away again."""
    plain = _without_support(placed_truth)
    assert not text_compliance(finish(plain), interaction="place_at_height").passed
    out = finish(plain, interaction="place_at_height", support_height_m=0.45)
    support = SupportBox.of(out)
    assert support is not None and support.top_m == pytest.approx(0.45)
    assert float(lowest_point(out)[-1]) == pytest.approx(0.45, abs=2e-3)  # metres: on top of the box
    end = out.object_pos[-1]
    assert support.over_top(end[None])[0]
    assert out.contacts[-10:, :2].max() < 0.5  # let go
    assert text_compliance(out, interaction="place_at_height").passed
    report = check_plausibility(out)
    assert report.plausible, report.reasons
    assert report.body_support_penetration_max_cm < 0.5
    assert not check_plausibility(_without_support(out)).plausible
    with pytest.raises(PlacingError, match="support_height_m"):
        finish(plain, interaction="place_at_height", support_height_m=1.5)


def test_the_support_is_drawn_and_sent_as_a_marker(placed_truth, tmp_path):
    from genhoi_core.export import ros_layout
    from genhoi_core.export.render import render_keyframes_png

    support = SupportBox.of(placed_truth)
    markers = ros_layout.marker_array_dict(placed_truth, 0, 0)["markers"]
    (cube,) = [m for m in markers if m["ns"] == ros_layout.SUPPORT_MARKER_NS]
    assert cube["type"] == ros_layout.MARKER_CUBE
    np.testing.assert_allclose([cube["scale"][k] for k in "xyz"], 2.0 * support.half_extents)
    np.testing.assert_allclose([cube["pose"]["position"][k] for k in "xyz"], support.center)
    assert not [m for m in ros_layout.marker_array_dict(_without_support(placed_truth), 0, 0)["markers"]
                if m["ns"] == ros_layout.SUPPORT_MARKER_NS]

    def image(seq, name):
        import imageio.v2 as imageio

        return imageio.imread(render_keyframes_png(seq, tmp_path / name, frames=[0]))[..., :3].astype(float) / 255.0

    with_box, without = image(placed_truth, "with.png"), image(_without_support(placed_truth), "without.png")
    changed = np.abs(with_box - without).max(axis=-1) > 0.1
    assert changed.sum() > 500  # pixels: the box is drawn
    shade = with_box[changed] / np.maximum(with_box[changed].max(axis=-1, keepdims=True), 1e-3)
    hue = np.asarray(ros_layout.SUPPORT_RGBA[:3]) / max(ros_layout.SUPPORT_RGBA[:3])
    assert np.median(np.abs(shade - hue).max(axis=-1)) < 0.05  # ... in the support's colour, shaded


def test_the_placed_path_comes_in_over_the_top_and_ends_on_it():
    from genhoi_core.stages import placing
    from genhoi_core.stages.finishing import _lift_envelope

    n, upright, top = 60, 0.2, 0.45
    z = np.full(n, upright)  # ContactDM's path never lifts it
    path = placing.path_height(z, upright, top, _lift_envelope(n, put_down=False), _lift_envelope(n, put_down=True))
    assert path[0] == pytest.approx(upright) and path[-1] == pytest.approx(upright + top)
    middle = slice(n // 3, 2 * n // 3)
    assert path[middle].min() >= upright + top + placing.CLEARANCE - 1e-9  # metres: over the box, clear of it


def test_the_set_down_moves_far_enough_for_the_box_to_miss_the_start():
    from genhoi_core.stages import placing

    # A 0.4 m wide object (half 0.2) moved along x: the box under it (0.25 reach) parts from the start box
    # at 0.2 + 0.25 + the clearance; moved diagonally, along whichever axis parts first.
    straight = np.array([[0.0, 0.0], [0.1, 0.0]])
    assert placing.clearing_move(straight, np.array([0.2, 0.2]), 0.25, 0.0) == pytest.approx(0.5)
    diagonal = np.array([[0.0, 0.0], [0.1, 0.1]])
    assert placing.clearing_move(diagonal, np.array([0.2, 0.2]), 0.25, 0.0) == pytest.approx(0.5 * np.sqrt(2))
    standing = np.zeros((2, 2))  # no displacement: ahead of the body (heading +y)
    assert placing.clearing_move(standing, np.array([0.3, 0.1]), 0.25, np.pi / 2) == pytest.approx(0.4)


@pytest.mark.parametrize("height", [0.1, 1.5, float("nan"), True, "0.4"])
def test_a_support_height_outside_the_range_is_refused(height):
    from genhoi_core.stages.placing import check_support_height

    with pytest.raises(PlacingError, match=r"\[0.2, 1\] m"):
        check_support_height(height)


def test_the_cli_states_the_placing_defaults():
    from genhoi_core.cli import generate as cli_generate
    from genhoi_core.stages import placing

    assert cli_generate._SUPPORT_HEIGHT_M == placing.DEFAULT_SUPPORT_HEIGHT_M
    assert cli_generate._SUPPORT_HEIGHT_RANGE_M == placing.SUPPORT_HEIGHT_RANGE_M


@pytest.mark.parametrize("text, metres", [
    ("Put the box on the 70 cm shelf.", 0.7),
    ("put it on a 0.8 m high table", 0.8),
    ("place the mug on the shelf at 55cm", 0.55),
    ("set the crate on the counter, 90 cm high", 0.9),
    ("put it on the shelf at a height of 0.65 m", 0.65),
    ("put the box on the table that is 75 cm high", 0.75),
    ("lift it 60 cm up onto the ledge", 0.6),
    ("put the box on the 2 ft table", 0.6096),
    ("put it on the 28-inch desk", 0.7112),
    ("put the 30 cm box on the 70 cm shelf", 0.7),  # the object's size is not the shelf's
    ("put the 30 cm box on the shelf", None),
    ("put the box on the table 2 m ahead", None),  # a distance, not a height
    ("carry 3 mugs to the shelf", None),
    ("Put the box up on the shelf.", None),
])
def test_the_height_a_text_writes_out_is_the_supports(text, metres):
    from genhoi_core.stages.placing import height_in_text

    assert height_in_text(text) == (pytest.approx(metres) if metres is not None else None)


@pytest.mark.parametrize("text, match", [
    ("put it on the 2 m shelf", r"support 2 m high .*\[0.2, 1\] m"),
    ("put it on the 10 cm ledge", r"support 0.1 m high"),
    ("put it on the 50 cm shelf, no, the 70 cm shelf", r"2 support heights \(\"50 cm shelf\", \"70 cm shelf\"\)"),
])
def test_a_text_asking_for_an_impossible_or_a_second_height_is_refused(text, match):
    from genhoi_core.stages.placing import TextHeightError, height_in_text
    from genhoi_core.text.validation import TextError

    with pytest.raises(TextHeightError, match=match) as info:
        height_in_text(text)
    assert isinstance(info.value, TextError)  # the ROS node answers INVALID_TEXT


def test_an_explicit_height_wins_over_the_text_and_the_text_over_the_default():
    from genhoi_core.pipeline import _support_height
    from genhoi_core.stages.placing import support_height

    assert support_height("put it on the 70 cm shelf", 0.5) == 0.5
    assert support_height("put it on the 70 cm shelf", None, 0.3) == 0.7
    assert support_height("put it on the shelf", None, 0.3) == 0.3
    with pytest.raises(PlacingError):
        support_height("put it on the shelf", 1.5)
    # only a placing text's height is read: a lift "1.5 m up" is not refused as a shelf
    assert _support_height("lift the box 1.5 m up and put it down", "lift_put_down", None, 0.4) == 0.4
    assert _support_height("put the box on the 70 cm shelf", "place_at_height", None, 0.4) == 0.7
