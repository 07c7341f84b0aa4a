#!/usr/bin/env python3
"""Benchmark: MuJoCo plausibility check of a 120-frame (4 s) sequence on this CPU.

Target (issue "Simulation"): kinematic + dynamic check >= 50x faster than real
time. Prints, in one process and on the same sequence: the full check
(kinematic + dynamic), the kinematic-only baseline, and the model build alone;
wall times are medians over --repeats runs after one warm-up run (the warm-up
pays torch/MuJoCo first-call costs and fills the convex-decomposition cache).

Sequences: the synthetic ground-truth generator's (``genhoi_core.data.generator``)
when it is importable, and always a scripted "raise the box" sequence (arms
forward, box held between the palms, arms pitch up over 4 s) with a box and
with a concave object (CoACD decomposition).

    .venv/bin/python benchmarks/bench_simulation.py [--repeats 5] [--profile-steps] [--compare-timestep 0.00833]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from genhoi_core import body, rotations, skeleton  # noqa: E402
from genhoi_core.sequence import HOISequence  # noqa: E402
from genhoi_core.simulation import check_plausibility_with_trace, model as sim_model  # noqa: E402

TARGET_REALTIME_FACTOR = 50.0  # x real time, the first simulation issue's target
FAST_TARGET_REALTIME_FACTOR = 300.0  # x real time, issue 17's target for the warm check


def _mesh(tm):
    from genhoi_core.geometry.mesh import ObjectMesh

    return ObjectMesh.from_arrays(tm.vertices, tm.faces)


def raise_box_sequence(mesh_kind: str = "box", num_frames: int = 120, fps: float = 30.0) -> HOISequence:
    """Arms forward holding an object between the palms; the arms pitch from 50 deg down to level."""
    import trimesh

    t = np.arange(num_frames) / (num_frames - 1)
    phase = np.clip((t - 1 / 6) / (4 / 6), 0, 1)
    pitch = np.radians(50.0) * (1 - (3 * phase**2 - 2 * phase**3))
    local = np.tile(np.eye(3), (num_frames, 22, 1, 1))

    def rot(axis, angle):
        return rotations.axis_angle_to_matrix(np.asarray(axis, float)[None] * np.asarray(angle)[:, None])

    pitch_rot = rot([0, 1, 0], pitch)
    local[:, skeleton.joint_index("left_shoulder")] = pitch_rot @ rot([0, 0, 1], np.full(num_frames, -np.pi / 2))
    local[:, skeleton.joint_index("right_shoulder")] = pitch_rot @ rot([0, 0, 1], np.full(num_frames, np.pi / 2))
    root = np.tile([0.0, 0.0, skeleton.standing_root_height()], (num_frames, 1))
    joints, global_rot = skeleton.forward_kinematics(root, local)
    # Box width: the gap between the palms (hand capsules), less 3 mm.
    p_l, p_r = body.part_index("left_hand"), body.part_index("right_hand")
    ends = body.capsule_endpoints_rest() - skeleton.rest_joints()[body.part_drivers()][:, None]
    wl = joints[0, skeleton.LEFT_WRIST] + ends[p_l] @ global_rot[0, skeleton.LEFT_WRIST].T
    wr = joints[0, skeleton.RIGHT_WRIST] + ends[p_r] @ global_rot[0, skeleton.RIGHT_WRIST].T
    width = (wl[:, 1].min() - body.BODY_PARTS[p_l].radius) - (wr[:, 1].max() + body.BODY_PARTS[p_r].radius) - 0.003
    if mesh_kind == "box":
        tm = trimesh.creation.box((0.1, width, 0.12))
    else:  # a concave "U" (a tray with walls), needs a convex decomposition
        base = trimesh.creation.box((0.1, width, 0.02))
        walls = [trimesh.creation.box((0.1, 0.02, 0.1)) for _ in range(2)]
        walls[0].apply_translation([0, width / 2 - 0.01, 0.05])
        walls[1].apply_translation([0, -width / 2 + 0.01, 0.05])
        tm = trimesh.boolean.union([base, *walls]) if trimesh.boolean.engines_available else \
            trimesh.util.concatenate([base, *walls])
        tm.apply_translation(-tm.bounds.mean(0))
    hands = joints[:, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]].mean(1)
    return HOISequence(joints=joints, local_rot6d=rotations.matrix_to_rot6d(local), root_pos=root,
                       object_pos=hands, object_rot=pitch_rot, contacts=np.tile([1.0, 1.0, 1.0, 1.0], (num_frames, 1)),
                       fps=fps, text="raise the box", object_mesh=_mesh(tm))


def _time(seq, dynamic: bool, repeats: int):
    report, trace = check_plausibility_with_trace(seq, dynamic=dynamic)  # warm-up
    walls, cpus, parts = [], [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        report, trace = check_plausibility_with_trace(seq, dynamic=dynamic)
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - start_cpu)
        parts.append(trace.timings_s)
    median = {k: statistics.median(p[k] for p in parts) for k in parts[0]}
    return statistics.median(walls), statistics.median(cpus), median, report, trace


def bench(name: str, seq: HOISequence, repeats: int) -> float:
    full_wall, full_cpu, full_parts, report, trace = _time(seq, True, repeats)
    kin_wall, kin_cpu, _, _, _ = _time(seq, False, repeats)
    duration = seq.duration_s
    hulls = len(sim_model.build_model(seq).physics.hulls)
    print(f"\n== {name}: {seq.num_frames} frames at {seq.fps:g} Hz = {duration:.1f} s of motion; object hulls: {hulls}; "
          f"{trace.substeps_per_frame} sub-steps/frame (dt {trace.timestep_s * 1000:.2f} ms)")
    print(f"   verdict: {report.verdict} {report.reasons if report.reasons else ''}")
    print(f"   full check (kinematic + dynamic): wall {full_wall * 1000:7.1f} ms -> {duration / full_wall:6.1f}x real time;"
          f" CPU {full_cpu * 1000:7.1f} ms -> {duration / full_cpu:6.1f}x  [wall: build {full_parts['build'] * 1000:.1f}"
          f" ms, kinematic {full_parts['kinematic'] * 1000:.1f} ms, dynamic {full_parts['dynamic'] * 1000:.1f} ms]")
    print(f"   baseline kinematic only:          wall {kin_wall * 1000:7.1f} ms -> {duration / kin_wall:6.1f}x real time;"
          f" CPU {kin_cpu * 1000:7.1f} ms -> {duration / kin_cpu:6.1f}x")
    steps = trace.substeps_per_frame * (seq.num_frames - 1)
    print(f"   dynamic: {steps} mj_step calls, {full_parts['dynamic'] / steps * 1e6:.1f} us per sub-step incl. Python")
    return duration / full_wall, duration / full_cpu


def step_profile(name: str, seq: HOISequence) -> None:
    """MuJoCo's own timers (MjData.timer) over one dynamic pass: where each mj_step's time goes."""
    import mujoco

    from genhoi_core.simulation import plausibility as P

    th, settings = P.PlausibilityThresholds(), P.SimSettings()
    sim = sim_model.build_model(seq, timestep=settings.max_timestep_s)
    human, obj = sim_model.human_pose_arrays(seq), P._object_trajectory(seq)
    kinematic = P._kinematic_pass(sim, seq, human, obj, th)
    P._dynamic_pass(sim, seq, human, obj, th, settings, kinematic)
    timer = sim.data.timer
    iterations, floor_contacts, other_contacts = _solver_stats(
        lambda: P._dynamic_pass(sim, seq, human, obj, th, settings, kinematic))
    steps = timer[mujoco.mjtTimer.mjTIMER_STEP].number
    parts = ", ".join(f"{label} {timer[t].duration / steps * 1e6:.1f} us" for label, t in (
        ("collision", mujoco.mjtTimer.mjTIMER_POS_COLLISION), ("constraint build", mujoco.mjtTimer.mjTIMER_POS_MAKE),
        ("solver", mujoco.mjtTimer.mjTIMER_CONSTRAINT), ("kinematics", mujoco.mjtTimer.mjTIMER_POS_KINEMATICS)))
    print(f"   {name}: {steps} mj_step, {timer[mujoco.mjtTimer.mjTIMER_STEP].duration / steps * 1e6:.1f} us each "
          f"({parts}); stepping alone {timer[mujoco.mjtTimer.mjTIMER_STEP].duration * 1000:.1f} ms = "
          f"{seq.duration_s / timer[mujoco.mjtTimer.mjTIMER_STEP].duration:.0f}x real time at most")
    print(f"   {name}: solver iterations per mj_step (Newton, tolerance {sim.model.opt.tolerance:g}, cap "
          f"{sim.model.opt.iterations}): 1 in {np.mean(iterations <= 1):.0%}, <= 3 in {np.mean(iterations <= 3):.0%}, "
          f"max {iterations.max()}, mean {iterations.mean():.2f} -- a lower cap or tolerance has little to cut; "
          f"contacts per step: {floor_contacts.mean():.1f} with the floor, {other_contacts.mean():.1f} others")


def _solver_stats(dynamic_pass) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per mj_step of one ``dynamic_pass()`` (mj_step wrapped meanwhile): MjData.solver_niter, and the
    contacts with a world-body geom (the floor) and the other contacts."""
    import mujoco

    iterations, floor, other, step = [], [], [], mujoco.mj_step

    def counted(m, d, *args):
        step(m, d, *args)
        iterations.append(int(d.solver_niter[0]))
        world = sum(m.geom_bodyid[c.geom1] == 0 or m.geom_bodyid[c.geom2] == 0 for c in d.contact[:d.ncon])
        floor.append(world)
        other.append(d.ncon - world)

    mujoco.mj_step = counted
    try:
        dynamic_pass()
    finally:
        mujoco.mj_step = step
    return np.asarray(iterations), np.asarray(floor), np.asarray(other)


def compare_timestep(timestep_s: float, count: int) -> None:
    """The check with a coarser physics step (the grasp weld's time constant raised to two steps,
    MuJoCo's minimum) against the default, on generator sequences: time and what changes."""
    from genhoi_core.data.generator import generate_sequence
    from genhoi_core.simulation import SimSettings

    default = SimSettings()
    coarse = SimSettings(max_timestep_s=timestep_s,
                         grasp_solref=(max(default.grasp_solref[0], 2 * timestep_s), default.grasp_solref[1]))
    times = {"default": [], "coarse": []}
    flips, moved = 0, []
    for seed in range(count):
        seq = generate_sequence(seed)
        reports = {}
        for label, settings in (("default", default), ("coarse", coarse)):
            check_plausibility_with_trace(seq, settings=settings)  # warm
            report, trace = check_plausibility_with_trace(seq, settings=settings)
            times[label].append(trace.timings_s["dynamic"])
            reports[label] = report
        flips += reports["default"].plausible != reports["coarse"].plausible
        moved.append(abs(reports["default"].tracking_position_error_mean_cm
                         - reports["coarse"].tracking_position_error_mean_cm))
    print(f"\n== physics step {timestep_s * 1000:.2f} ms (weld time constant {coarse.grasp_solref[0]:g} s) against "
          f"{default.max_timestep_s * 1000:.2f} ms, {count} generator sequences: dynamic pass median "
          f"{statistics.median(times['coarse']) * 1000:.1f} ms against {statistics.median(times['default']) * 1000:.1f}"
          f" ms; verdicts that change: {flips}; mean tracking error moves by up to {max(moved):.2f} cm "
          f"(median {statistics.median(moved):.2f} cm)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile-steps", action="store_true", help="also print MuJoCo's per-step timers, solver iterations and contacts")
    parser.add_argument("--compare-timestep", type=float, default=None, metavar="S",
                        help="also compare the check with a physics step of S seconds on generator sequences")
    parser.add_argument("--compare-count", type=int, default=12, help="sequences for --compare-timestep")
    args = parser.parse_args(argv)
    factors = {}
    try:
        from genhoi_core.data.generator import generate_sequence
    except ImportError:
        print("(genhoi_core.data.generator not available: benchmarking scripted sequences only)")
    else:
        factors["synthetic ground truth (seed 0)"] = bench("synthetic ground truth (seed 0)",
                                                           generate_sequence(0), args.repeats)
    factors["raise the box"] = bench("raise the box", raise_box_sequence("box"), args.repeats)
    factors["raise the U-tray (CoACD)"] = bench("raise the U-tray (CoACD)", raise_box_sequence("tray"), args.repeats)
    if args.profile_steps:
        print("\nper-step MuJoCo timers (one dynamic pass each):")
        if "synthetic ground truth (seed 0)" in factors:
            step_profile("synthetic ground truth (seed 0)", generate_sequence(0))
        step_profile("raise the box", raise_box_sequence("box"))
    if args.compare_timestep is not None:
        compare_timestep(args.compare_timestep, args.compare_count)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\ntarget >= {TARGET_REALTIME_FACTOR:g}x real time (full check; {os.cpu_count()} CPUs, load average "
          f"{load:.1f} -- wall time inflates when other processes share the cores, CPU time much less):")
    for name, (wall, cpu) in factors.items():
        print(f"   {name}: wall {wall:.1f}x {'OK' if wall >= TARGET_REALTIME_FACTOR else 'BELOW TARGET'}, "
              f"CPU {cpu:.1f}x {'OK' if cpu >= TARGET_REALTIME_FACTOR else 'BELOW TARGET'}; "
              f"issue 17's {FAST_TARGET_REALTIME_FACTOR:g}x (wall): "
              f"{'met' if wall >= FAST_TARGET_REALTIME_FACTOR else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
