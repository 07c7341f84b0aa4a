"""MuJoCo replay of generated interactions and a physical plausibility report.

    from genhoi_core.simulation import check_plausibility
    report = check_plausibility(seq)          # HOISequence -> PlausibilityReport
    print(report.summary()); report.to_json()

See ``plausibility.py`` for what is checked and ``model.py`` for the MuJoCo model
(humanoid from :data:`genhoi_core.body.BODY_PARTS`, floor, convex-decomposed
object). docs/simulation.md has the details and the defaults.
"""

from genhoi_core.simulation.model import (SimModel, build_model, humanoid_mjcf, object_physics, scene_mjcf,
                                          sim_dir)
from genhoi_core.simulation.plausibility import (PlausibilityReport, PlausibilityThresholds, SimSettings, SimTrace,
                                                 check_plausibility, check_plausibility_with_trace,
                                                 foot_sliding_cm_per_frame)

__all__ = [
    "PlausibilityReport", "PlausibilityThresholds", "SimModel", "SimSettings", "SimTrace", "build_model",
    "check_plausibility", "check_plausibility_with_trace", "foot_sliding_cm_per_frame", "humanoid_mjcf",
    "object_physics", "scene_mjcf", "sim_dir",
]
