# Physical plausibility report for one HOITrajectory, produced by a simulator
# check. Lengths in centimetres (cm), angles in degrees (deg), durations in
# seconds (s); geometry is evaluated in the world frame (REP-103: z up, metres
# in the trajectory, floor at z = 0).

# stamp: time the report was made; frame_id: the world frame of the trajectory.
std_msgs/Header header

# request_id of the HOITrajectory this report is about ("" if none).
string request_id

# True when no check failed (then verdict == "plausible").
bool plausible

# "plausible" or "implausible".
string verdict

# Human-readable reasons for an "implausible" verdict, one per failed check
# (empty when plausible).
string[] reasons

# --- human-object penetration -------------------------------------------------
# Maximum penetration depth of the human body into the object over all frames (cm).
float32 max_penetration_cm
# Mean penetration depth over frames with penetration (cm; 0 when none).
float32 mean_penetration_cm
# Number of frames whose human-object penetration exceeds the threshold (frames).
uint32 frames_over_threshold

# --- floor ---------------------------------------------------------------------
# Maximum depth of the object below the floor plane z = 0 (cm).
float32 object_floor_penetration_max_cm
# Maximum depth of either foot below the floor plane z = 0 (cm).
float32 foot_floor_penetration_max_cm

# --- support surface (a shelf or table in the scene; 0 when there is none) ------
# Maximum depth of the object inside the support box (cm).
float32 object_support_penetration_max_cm
# Maximum depth of any body capsule inside the support box (cm).
float32 body_support_penetration_max_cm

# --- floating object -----------------------------------------------------------
# Number of frames in which the object is neither supported nor held (frames).
uint32 floating_frames
# Length of the longest run of consecutive floating frames (frames).
uint32 longest_floating_run

# --- contacts and feet ---------------------------------------------------------
# Fraction of frames where the predicted contact labels agree with the geometric
# contacts (unitless, in [0, 1]).
float32 contact_label_agreement
# Mean foot sliding while the foot is near the floor (cm per frame).
float32 foot_sliding_cm_per_frame

# --- dynamic tracking (simulated object following the generated trajectory) ----
# Object position tracking error, mean and max over frames (cm).
float32 tracking_position_error_mean_cm
float32 tracking_position_error_max_cm
# Object rotation tracking error (geodesic angle), mean and max over frames (deg).
float32 tracking_rotation_error_mean_deg
float32 tracking_rotation_error_max_deg
# True when the simulated object fell out of the hands while it should be held.
bool dropped
# True when the simulated object was pushed away by the body (no grasp).
bool pushed_away

# --- per body part (parallel arrays of equal length) ---------------------------
# Body part names (e.g. "left_hand", "pelvis").
string[] body_parts
# Maximum penetration of each body part into the object (cm), same order.
float32[] body_part_max_penetration_cm

# --- simulation cost -----------------------------------------------------------
# Wall-clock time the simulation took (s).
float32 sim_duration_s
# Simulated time divided by wall-clock time (unitless; > 1 is faster than real time).
float32 realtime_factor
