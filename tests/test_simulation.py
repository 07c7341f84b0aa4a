"""MuJoCo replay and plausibility report: known-answer scenes built by hand."""

from __future__ import annotations

import argparse
import json
import math
import warnings
from dataclasses import fields
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from genhoi_core import body, rotations, skeleton
from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.sequence import HOISequence
from genhoi_core.simulation import (PlausibilityReport, PlausibilityThresholds, SimSettings, check_plausibility,
                                    check_plausibility_with_trace, foot_sliding_cm_per_frame, model as sim_model)

ROOT = Path(__file__).resolve().parent.parent
MSG_FILE = ROOT / "msg" / "msg" / "PlausibilityReport.msg"


# ----------------------------------------------------------------------------- scene helpers

def _rz(deg):
    return rotations.axis_angle_to_matrix(np.array([0.0, 0.0, math.radians(deg)]))


def _pose(arms_forward: bool = False) -> np.ndarray:
    """(22, 3, 3) local rotations: the T-pose, or both arms pointing forward (+x)."""
    local = np.tile(np.eye(3), (22, 1, 1))
    if arms_forward:
        local[skeleton.joint_index("left_shoulder")] = _rz(-90)
        local[skeleton.joint_index("right_shoulder")] = _rz(90)
    return local


def _box(extents) -> ObjectMesh:
    tm = trimesh.creation.box(extents)
    return ObjectMesh.from_arrays(tm.vertices, tm.faces, name="box")


def _sequence(local, object_pos, mesh, contacts=(0, 0, 1, 1), num_frames=60) -> HOISequence:
    root = np.tile([0.0, 0.0, skeleton.standing_root_height()], (num_frames, 1))
    return HOISequence.from_local_rotations(
        root_pos=root, local_rot=np.tile(local, (num_frames, 1, 1, 1)),
        object_pos=np.tile(np.asarray(object_pos, float), (num_frames, 1)),
        object_rot=np.tile(np.eye(3), (num_frames, 1, 1)),
        contacts=np.tile(np.asarray(contacts, float), (num_frames, 1)), object_mesh=mesh)


def _capsule(local, part: str):
    """World end points (2, 3) and radius of a body part capsule in pose ``local`` (standing)."""
    seq = _sequence(local, [0.0, 0.0, 1.0], _box((0.1, 0.1, 0.1)), num_frames=1)
    positions, rot24, _ = sim_model.human_pose_arrays(seq)
    p = body.part_index(part)
    driver = body.part_drivers()[p]
    local_ends = sim_model._part_local_ends(seq.rest_offsets)[p]
    return positions[0, driver] + local_ends @ rot24[0, driver].T, body.BODY_PARTS[p].radius


def _held_box_sequence(num_frames=60) -> HOISequence:
    """Arms forward, a box between the palms (3 mm gaps), both hand labels on."""
    local = _pose(arms_forward=True)
    left, radius = _capsule(local, "left_hand")
    right, _ = _capsule(local, "right_hand")
    inner_left, inner_right = left[:, 1].min() - radius, right[:, 1].max() + radius
    probe = _sequence(local, [0, 0, 1], _box((0.1, 0.1, 0.1)), num_frames=1)
    hands = probe.joints[0, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]
    centre = [hands[:, 0].mean(), (inner_left + inner_right) / 2, hands[:, 2].mean()]
    return _sequence(local, centre, _box((0.1, inner_left - inner_right - 0.006, 0.12)), contacts=(1, 1, 1, 1),
                     num_frames=num_frames)


def _left_hand_joint():
    return _sequence(_pose(), [0, 0, 1], _box((0.1, 0.1, 0.1)), num_frames=1).joints[0, skeleton.LEFT_HAND]


# ----------------------------------------------------------------------------- assets and names

def test_shipped_mjcf_matches_a_fresh_generation():
    folder = sim_model.sim_dir()
    for name, generate in sim_model.SHIPPED_ASSETS.items():
        assert (folder / name).read_text() == generate(), \
            f"sim/{name} is stale: run .venv/bin/python scripts/make_sim_assets.py"


def test_body_and_geom_names_match_the_skeleton_and_capsule_table():
    model = mujoco.MjModel.from_xml_path(str(sim_model.sim_dir() / "scene.xml"))
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
    assert bodies == list(skeleton.JOINT_NAMES)
    assert model.nmocap == skeleton.NUM_JOINTS and model.njnt == 0  # kinematic humanoid: mocap bodies only
    radii = body.capsule_radii()
    for p, part in enumerate(body.BODY_PARTS):
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, part.name)
        assert g >= 0, part.name
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) == part.driver
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
        assert model.geom_size[g, 0] == pytest.approx(radii[p], abs=1e-6)


def test_humanoid_is_sized_for_the_sequence_body_shape():
    offsets = skeleton.BodyShape(height_scale=1.1, arm_scale=0.9).offsets()
    seq = _sequence(_pose(), [0.6, 0, 0.1], _box((0.2, 0.2, 0.2)), num_frames=2)
    seq.rest_offsets = offsets.astype(np.float32)
    sim = sim_model.build_model(seq)
    expected = body.capsule_endpoints_rest(offsets)
    half_lengths = sim.model.geom_size[sim.part_geom, 1]
    assert np.allclose(2 * half_lengths, np.linalg.norm(expected[:, 1] - expected[:, 0], axis=1), atol=1e-4)


def test_report_fields_map_one_to_one_onto_the_ros_message():
    if not MSG_FILE.is_file():
        pytest.skip("msg/msg/PlausibilityReport.msg not in this checkout")
    names = []
    for line in MSG_FILE.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            names.append(line.split()[1])
    names = [n for n in names if n not in ("header", "request_id")]
    assert [f.name for f in fields(PlausibilityReport)] == names


# ----------------------------------------------------------------------------- known-answer scenes

def test_box_held_between_the_palms_is_plausible():
    report, trace = check_plausibility_with_trace(_held_box_sequence())
    assert report.plausible, report.reasons
    assert report.max_penetration_cm == 0.0 and report.floating_frames == 0
    assert report.contact_label_agreement == 1.0
    assert trace.grasp_active.all()  # labels on and palms within the contact distance: grasp held
    assert report.tracking_position_error_max_cm < 1.0 and not report.dropped and not report.pushed_away


def test_box_hovering_away_from_the_body_floats():
    seq = _sequence(_pose(), [0.8, 0.0, 1.2], _box((0.2, 0.2, 0.2)))
    report = check_plausibility(seq)
    assert not report.plausible
    assert report.floating_frames == seq.num_frames and report.longest_floating_run == seq.num_frames
    assert any("floats" in r for r in report.reasons)
    assert report.tracking_position_error_max_cm > 50  # under gravity it falls to the floor


def test_contact_labels_without_geometric_contact_do_not_hold_the_object():
    """Telekinesis: hand labels on, hands 30+ cm away -> no grasp, the object drops."""
    seq = _sequence(_pose(), [0.8, 0.0, 1.2], _box((0.2, 0.2, 0.2)), contacts=(1, 1, 1, 1))
    report, trace = check_plausibility_with_trace(seq)
    assert report.dropped and not report.plausible
    assert not trace.grasp_active.any()
    assert report.contact_label_agreement == 0.0


def test_hand_five_cm_inside_the_box():
    left, radius = _capsule(_pose(), "left_hand")  # T-pose: the left hand points along +y
    tip = left[:, 1].max() + radius
    hand = _left_hand_joint()
    seq = _sequence(_pose(), [hand[0], tip - 0.05 + 0.15, hand[2]], _box((0.3, 0.3, 0.3)), contacts=(1, 0, 1, 1))
    report = check_plausibility(seq, dynamic=False)
    assert report.max_penetration_cm == pytest.approx(5.0, abs=0.5)
    per_part = dict(zip(report.body_parts, report.body_part_max_penetration_cm))
    assert per_part["left_hand"] == pytest.approx(5.0, abs=0.5)
    assert report.frames_over_threshold == seq.num_frames and not report.plausible
    assert math.isnan(report.tracking_position_error_mean_cm)  # dynamic check not run


def test_thin_plate_through_the_forearm_is_as_deep_as_half_its_thickness():
    """Depth is the deepest body point below the surface (1 cm for a 2 cm plate through the
    forearm), not MuJoCo's separating distance (radius + half thickness or more)."""
    (a, b), _ = _capsule(_pose(), "left_forearm")
    seq = _sequence(_pose(), (a + b) / 2, _box((0.3, 0.02, 0.3)), num_frames=3)
    report, trace = check_plausibility_with_trace(seq, dynamic=False)
    per_part = dict(zip(report.body_parts, report.body_part_max_penetration_cm))
    assert per_part["left_forearm"] == pytest.approx(1.0, abs=0.05)
    forearm = body.part_index("left_forearm")
    assert -trace.part_distance_m[0, forearm] > 0.04  # MuJoCo's distance: the full separating translation


def test_box_on_the_floor_untouched_is_plausible():
    report = check_plausibility(_sequence(_pose(), [0.6, 0.0, 0.1], _box((0.2, 0.2, 0.2))))
    assert report.plausible, report.reasons
    assert report.object_floor_penetration_max_cm < 0.1 and report.tracking_position_error_max_cm < 0.5


def test_object_below_the_floor_is_reported():
    report = check_plausibility(_sequence(_pose(), [0.6, 0.0, 0.05], _box((0.2, 0.2, 0.2))), dynamic=False)
    assert report.object_floor_penetration_max_cm == pytest.approx(5.0, abs=0.01)
    assert any("floor" in r for r in report.reasons)


def test_a_hand_under_the_object_supports_it_through_contact():
    """The mocap humanoid collides with the free object: a box on an open palm stays up
    (grasp assistance off, so only contact forces hold it); without the hand it falls."""
    local = _pose()
    (a, b), radius = _capsule(local, "left_hand")
    hand = _left_hand_joint()
    s = (hand[1] - a[1]) / (b[1] - a[1])
    top = a + s * (b - a)  # the capsule axis under the hand joint
    mesh = _box((0.06, 0.1, 0.02))
    on_palm = _sequence(local, [top[0], top[1], top[2] + radius + 0.01], mesh)
    settings = SimSettings(grasp_assist=False)
    report = check_plausibility(on_palm, settings=settings)
    assert report.floating_frames == 0
    assert report.tracking_position_error_max_cm < 2.0 and not report.dropped and not report.pushed_away
    arms_down = np.tile(np.eye(3), (22, 1, 1))
    arms_down[skeleton.joint_index("left_shoulder")] = rotations.axis_angle_to_matrix(np.array([-1.4, 0.0, 0.0]))
    no_hand = _sequence(arms_down, on_palm.object_pos[0], mesh)
    assert check_plausibility(no_hand, settings=settings).tracking_position_error_max_cm > 50


def test_foot_sliding_known_answer():
    joints = np.zeros((11, 24, 3))
    joints[:, list(skeleton.FOOT_JOINTS), 0] = np.arange(11)[:, None] * 0.01  # 1 cm per frame, on the floor
    # weight 2 - 2^0 = 1: each joint slides 10 x 1 cm over 11 frames
    assert foot_sliding_cm_per_frame(joints) == pytest.approx(10 / 11)
    joints[:, :, 2] = 0.5  # lifted feet do not count
    assert foot_sliding_cm_per_frame(joints) == 0.0


def test_thresholds_are_parameters():
    seq = _held_box_sequence(num_frames=20)
    strict = PlausibilityThresholds(contact_distance_cm=0.5, min_contact_label_agreement=0.9)
    report = check_plausibility(seq, thresholds=strict, dynamic=False)
    assert report.contact_label_agreement == 0.0 and not report.plausible
    with pytest.raises(GenHOIError):
        PlausibilityThresholds(penetration_cm=-1)
    with pytest.raises(GenHOIError):
        SimSettings(density_kg_m3=0)


# ----------------------------------------------------------------------------- object import

def test_mass_is_volume_times_density():
    seq = _sequence(_pose(), [0.6, 0, 0.1], _box((0.2, 0.1, 0.3)), num_frames=2)
    sim = sim_model.build_model(seq, density_kg_m3=250.0)
    assert sim.physics.decomposition == "convex"
    assert sim.model.body_mass[sim.object_body] == pytest.approx(0.2 * 0.1 * 0.3 * 250.0, rel=1e-6)


def test_concave_mesh_is_decomposed_cached_and_falls_back(tmp_path, monkeypatch):
    monkeypatch.setenv("GENHOI_CACHE_DIR", str(tmp_path))
    ring = trimesh.creation.annulus(r_min=0.05, r_max=0.1, height=0.1)
    mesh = ObjectMesh.from_arrays(ring.vertices, ring.faces, name="ring")
    hulls, how = sim_model.convex_decomposition(mesh, max_hulls=8, method="reference")
    assert how == "coacd" and 2 <= len(hulls) <= 8
    assert list((tmp_path / "coacd").glob(f"{mesh.sha256}_*.npz"))

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(sim_model, "_run_coacd", broken)
    cached, how = sim_model.convex_decomposition(mesh, max_hulls=8, method="reference")  # cached: no CoACD
    assert how == "coacd" and len(cached) == len(hulls)
    with pytest.warns(RuntimeWarning, match="CoACD"):
        fallback, how = sim_model.convex_decomposition(mesh, max_hulls=7, method="reference")  # CoACD fails
    assert how == "convex_hull_fallback" and len(fallback) == 1


def _inside_any(hulls, point) -> bool:
    from scipy.spatial import Delaunay

    return any(Delaunay(h).find_simplex(np.asarray(point, float)) >= 0 for h in hulls)


def test_new_concave_mesh_past_the_budget_gets_the_axis_split(tmp_path, monkeypatch):
    """No waiting for CoACD: with the default (zero) budget the axis split answers without starting
    CoACD at all, keeps the ring's hole open, covers its wall, and is cached."""
    monkeypatch.setenv("GENHOI_CACHE_DIR", str(tmp_path))
    ring = trimesh.creation.annulus(r_min=0.05, r_max=0.1, height=0.1)
    mesh = ObjectMesh.from_arrays(ring.vertices, ring.faces, name="ring")

    def no_coacd(*args, **kwargs):
        raise AssertionError("CoACD started with a zero budget")

    monkeypatch.setattr(sim_model, "_start_coacd", no_coacd)
    assert sim_model.DECOMPOSITION_BUDGET_S == 0.0
    hulls, how = sim_model.convex_decomposition(mesh, max_hulls=8)
    assert how == "axis_split" and 4 <= len(hulls) <= 8
    assert not _inside_any(hulls, [0, 0, 0]) and not _inside_any(hulls, [0.02, 0.01, 0.04])  # the hole
    for angle in np.linspace(0, 2 * np.pi, 12, endpoint=False):  # the wall, all the way round
        assert _inside_any(hulls, [0.075 * np.cos(angle), 0.075 * np.sin(angle), 0.0])
    assert max(np.abs(h).max(axis=0)[2] for h in hulls) <= 0.05 + 1e-9  # no piece pokes out of the mesh
    assert list(tmp_path.rglob("*.npz")), "the split is cached on disk"
    again, how = sim_model.convex_decomposition(mesh, max_hulls=8)
    assert how == "axis_split" and len(again) == len(hulls)
    assert all(np.array_equal(a, b) for a, b in zip(again, hulls))


def test_crashing_coacd_falls_back_to_the_axis_split(tmp_path, monkeypatch):
    import subprocess
    import sys

    monkeypatch.setenv("GENHOI_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(sim_model, "_start_coacd", lambda *args: subprocess.Popen(
        [sys.executable, "-c", "import sys; sys.exit('segfault, say')"], stderr=subprocess.PIPE, text=True))
    box = trimesh.creation.box((0.3, 0.2, 0.1))
    step = trimesh.util.concatenate([box, box.copy().apply_translation([0.1, 0.0, 0.1])])  # an L profile
    mesh = ObjectMesh.from_arrays(step.vertices, step.faces, name="step")
    hulls, how = sim_model.convex_decomposition(mesh, max_hulls=6, budget_s=30.0)
    assert how == "axis_split" and 2 <= len(hulls) <= 6
    assert not _inside_any(hulls, [-0.1, 0.0, 0.12])  # above the lower step: empty
    assert _inside_any(hulls, [-0.1, 0.0, 0.0]) and _inside_any(hulls, [0.1, 0.0, 0.12])
    with pytest.raises(GenHOIError, match="unknown decomposition method"):
        sim_model.convex_decomposition(mesh, method="vhacd")
    with pytest.raises(GenHOIError, match="decomposition must be one of"):
        SimSettings(decomposition="vhacd")


def test_missing_mesh_is_a_genhoi_error():
    seq = _sequence(_pose(), [0.6, 0, 0.1], None, num_frames=2)
    with pytest.raises(GenHOIError, match="no object mesh"):
        check_plausibility(seq)


# ----------------------------------------------------------------------------- outputs

def test_report_json_round_trip():
    report = check_plausibility(_held_box_sequence(num_frames=10), dynamic=False)
    data = json.loads(report.to_json())
    assert data["tracking_position_error_mean_cm"] is None  # NaN -> null when the dynamic check is off
    again = PlausibilityReport.from_dict(data)
    assert again.to_dict().keys() == report.to_dict().keys()
    assert again.body_part_max_penetration_cm == report.body_part_max_penetration_cm
    assert "verdict: plausible" in report.summary()


def test_cli_check(tmp_path, capsys):
    from genhoi_core.cli import sim as sim_cli

    parser = argparse.ArgumentParser(prog="genhoi")
    sim_cli.add_parser(parser.add_subparsers(dest="command"))
    path = _held_box_sequence(num_frames=20).save_npz(tmp_path / "held.npz")
    out = tmp_path / "report.json"
    args = parser.parse_args(["sim", "check", str(path), "--json", str(out), "--density", "300"])
    assert args.func(args) == 0
    assert json.loads(out.read_text())["verdict"] == "plausible"
    assert "verdict: plausible" in capsys.readouterr().out
    args = parser.parse_args(["sim", "check", str(tmp_path / "missing.npz")])
    with pytest.raises(GenHOIError, match="does not exist"):
        args.func(args)
    args = parser.parse_args(["sim", "check", str(path), "--video", str(tmp_path / "v.avi")])
    with pytest.raises(GenHOIError, match="gif"):
        args.func(args)


def test_cli_dispatcher_exit_status(tmp_path):
    cli = pytest.importorskip("genhoi_core.cli")
    path = _sequence(_pose(), [0.8, 0.0, 1.2], _box((0.2, 0.2, 0.2)), num_frames=20).save_npz(tmp_path / "f.npz")
    assert cli.main(["sim", "check", str(path), "--no-dynamic"]) == 1  # implausible
    assert cli.main(["sim", "check", str(tmp_path / "nope.npz")]) == 2  # bad input


def test_video_gif(tmp_path):
    from genhoi_core.simulation.render import render_video

    out = tmp_path / "v.gif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no OpenGL here -> matplotlib fallback
        backend = render_video(_held_box_sequence(num_frames=6), out, max_frames=3, width=96, height=72)
    assert backend in ("mujoco", "matplotlib") and out.stat().st_size > 0


# ----------------------------------------------------------------------------- synthetic ground truth

def test_synthetic_ground_truth_is_plausible():
    from genhoi_core.data.generator import generate_sequence

    for seed in range(3):
        seq = generate_sequence(seed)
        report = check_plausibility(seq)
        assert report.plausible, (seed, seq.text, report.reasons)


def test_video_matplotlib_fallback_shows_every_requested_frame(tmp_path):
    import imageio.v3 as iio

    from genhoi_core.simulation.render import render_video

    out = tmp_path / "m.gif"
    assert render_video(_held_box_sequence(num_frames=6), out, max_frames=3, width=96, height=72,
                        backend="matplotlib") == "matplotlib"
    assert iio.imread(out, index=None).shape[:3] == (3, 72, 96)
