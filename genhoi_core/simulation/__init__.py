"""MuJoCo replay of generated interactions and a physical plausibility report.

    from genhoi_core.simulation import check_plausibility
    report = check_plausibility(seq)          # HOISequence -> PlausibilityReport
    print(report.summary()); report.to_json()

See ``plausibility.py`` for what is checked and ``model.py`` for the MuJoCo model
(humanoid from :data:`genhoi_core.body.BODY_PARTS`, floor, convex-decomposed
object). docs/simulation.md has the details and the defaults.
"""

from genhoi_core.lazy import lazy_attributes

# Loaded on first use (PEP 562), so that ``genhoi_core.simulation.defaults`` -- all the
# command-line parser needs -- does not import MuJoCo and torch.
_EXPORTS = {
    "SimModel": "model", "build_model": "model", "humanoid_mjcf": "model", "object_physics": "model",
    "scene_mjcf": "model", "sim_dir": "model",
    "PlausibilityReport": "plausibility", "PlausibilityThresholds": "plausibility", "SimSettings": "plausibility",
    "SimTrace": "plausibility", "check_plausibility": "plausibility",
    "check_plausibility_with_trace": "plausibility", "foot_sliding_cm_per_frame": "plausibility",
    "prepare_object": "plausibility", "simulate_object": "plausibility",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS, globals())
