# SPDX-License-Identifier: Apache-2.0
# genhoi ROS 2 parameters (ros2 params form). Used by launch/genhoi.launch.py
# (parameters=[this file]) and by `genhoi bringup --params config/genhoi.yaml`.
# Every parameter is described in docs/ros.md (types, ranges, units); values
# here are the defaults. Write floats with a decimal point (2.0, not 2).
generator:
  ros__parameters:
    weights: ""            # checkpoint dir; "" = genhoi_core/weights (read-only)
    device: cpu            # cpu | cuda | cuda:N (read-only)
    sampler: ddim          # default sampler of a goal: ddim | ddpm
    sampler_steps: 50      # DDIM steps, 1..1000
    guidance: true         # reconstruction guidance in the last denoising steps
    seed: 0                # default seed (goal seed -1, topic commands), 0..2^31-1
    fps: 30                # stream rate of joint_states/object_pose/markers (Hz), 1..240
    frame_id: world        # fixed frame and URDF root link (z up, metres)
    frame_prefix: ""       # prepended to every TF frame / header frame_id, e.g. "robot1/"
    # mesh_roots: where mesh URIs may point; settable at run time. Left out, the default is
    # package://genhoi_ros, the meshes shipped with genhoi_core and ~/.local/share/genhoi/meshes.
    mesh_uri: ""           # mesh file for ~/command when none came on ~/object_mesh
    max_queue: 4           # goals that may wait behind the running one, 0..64
    max_mesh_faces: 200000
    marker_max_faces: 2000 # object TRIANGLE_LIST budget per marker
    stream: true           # stream every frame on joint_states/object_pose/markers and /tf
    publish_robot_description: true
    publish_body_tf: true  # body URDF transforms on /tf (the launch file turns it off with robot_state_publisher)

replay:
  ros__parameters:
    trajectory_topic: generator/trajectory      # relative: follows the namespace
    mesh_topic: generator/trajectory_mesh
    dynamic: true          # also run the dynamic (gravity) check
    mesh_wait_s: 2.0       # s to wait for a trajectory's mesh on mesh_topic
    max_mesh_faces: 200000
