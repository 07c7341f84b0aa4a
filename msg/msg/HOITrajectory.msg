# A generated 4D human-object interaction (HOI) sequence.
#
# Frame conventions (REP-103): every position is in the world frame given by
# header.frame_id (default "world"): right-handed, z up, x forward, metres.
# Time is in seconds; frame i is at header.stamp + i / fps.
#
# Per-frame data is stored in flat float32 arrays (row-major, frame index
# slowest) instead of nested messages, because nested message arrays are slow
# to build and read in rclpy. With T = num_frames:
#   joint_positions        T x 24 x 3
#   local_rotations_6d     T x 22 x 6
#   root_positions         T x 3
#   object_positions       T x 3
#   object_orientations    T x 4
#   contact_probabilities  T x 4
#   rest_offsets           24 x 3 (per sequence, or empty)
# genhoi_ros.conversions is the one place that packs and unpacks these arrays.

# stamp: time of frame 0 (s); frame_id: the world frame (z up, metres).
std_msgs/Header header

# Identifier of the request that produced this sequence (free text, "" if none).
string request_id

# The text prompt that the sequence was generated from (UTF-8, "" if none).
string text

# Frame rate (Hz, frames per second); genhoi's native rate is 30.
float32 fps

# Number of frames T (count); genhoi's native window is 120 (4 s at 30 Hz).
uint32 num_frames

# The 24 skeleton joint names (SMPL 22 body joints + left/right hand), in the
# order used by joint_positions; equals genhoi_core.skeleton.JOINT_NAMES.
string[] joint_names

# Global joint positions (m, world frame), T x 24 x 3 flattened row-major:
# index ((t * 24) + j) * 3 + k for frame t, joint j, axis k in (x, y, z).
float32[] joint_positions

# Local joint rotations in the 6D representation (unitless), T x 22 x 6
# flattened row-major, one 6-vector per SMPL body joint. Each local rotation
# matrix R (3 x 3, child relative to parent joint frame; joint 0 relative to
# the world frame) is stored as R[:, :2] flattened row-major:
# (R00, R01, R10, R11, R20, R21).
float32[] local_rotations_6d

# Root (pelvis) positions (m, world frame), T x 3 flattened row-major.
float32[] root_positions

# Object positions (m, world frame), T x 3 flattened row-major: the origin of the
# object mesh's own (canonical) frame, expressed in the world frame.
float32[] object_positions

# Object orientations (unitless unit quaternion, world frame), T x 4 flattened
# row-major, component order x, y, z, w (ROS order): rotation from the object
# mesh's canonical frame to the world frame.
float32[] object_orientations

# Contact probabilities (unitless, in [0, 1]), T x 4 flattened row-major, in the
# order left_hand, right_hand, left_foot, right_foot.
float32[] contact_probabilities

# Body proportions used for forward kinematics (m): for each of the 24 joints
# its offset from the parent joint in the parent's rest frame (same axes as the
# world frame in the T-pose), 24 x 3 flattened row-major; joint 0 (pelvis) is
# (0, 0, 0). Empty means genhoi's default (SMPL neutral,
# genhoi_core.skeleton.REST_OFFSETS).
float32[] rest_offsets

# Where the object mesh can be read (URI, e.g. "file:///path/box.obj"; "" if
# unknown). Vertices are in metres in the object's canonical frame.
string object_mesh_uri

# SHA-256 of the object mesh file's bytes (64 lowercase hex digits; "" if unknown).
string object_mesh_sha256

# Extra JSON-encoded information about how the sequence was made (seed,
# keyframe indices, timings in s, ...): a JSON object, "" if none. Its
# "support" entry, when present, is part of the scene: the shelf or table the
# object is put on, {"center": [x, y, z], "half_extents": [hx, hy, hz]} (world
# frame, m; a box standing on the floor), which the MuJoCo check collides with.
string metadata_json
