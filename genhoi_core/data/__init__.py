"""Procedural 4D HOI data: object library + splits, motion synthesis, interactions, text.

No HOI dataset can be downloaded here, so genhoi trains on sequences this
package generates (docs/data.md)::

    from genhoi_core.data import generate_sequence, INTERACTIONS
    seq = generate_sequence(7, interaction="push", split="seen")  # -> HOISequence
    pose = generate_static_pose(7, kind="hold")  # -> one-frame HOISequence (static 3D HOI)
"""

from genhoi_core.lazy import lazy_attributes

# Loaded on first use (PEP 562): inference imports a few of these modules (motion, types, store),
# and the generator and object library behind the rest would add to every cold CLI run.
_EXPORTS = {
    "GenerationError": "generator", "foot_sliding": "generator", "generate_sequence": "generator",
    "physical_checks": "generator",
    "INTERACTIONS": "types", "TRAINING_INTERACTIONS": "types", "get_type": "types",
    "SPLITS": "objects", "LibraryObject": "objects", "get_object": "objects", "sample_object": "objects",
    "split_object_names": "objects",
    "STATIC_KINDS": "static_poses", "generate_static_pose": "static_poses",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS, globals())
