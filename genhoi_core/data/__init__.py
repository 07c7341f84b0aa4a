"""Procedural 4D HOI data: object library + splits, motion synthesis, interactions, text.

No HOI dataset can be downloaded here, so genhoi trains on sequences this
package generates (docs/data.md)::

    from genhoi_core.data import generate_sequence, INTERACTIONS
    seq = generate_sequence(7, interaction="push", split="seen")  # -> HOISequence
    pose = generate_static_pose(7, kind="hold")  # -> one-frame HOISequence (static 3D HOI)
"""

from genhoi_core.data.generator import (GenerationError, foot_sliding, generate_sequence,  # noqa: F401
                                        physical_checks)
from genhoi_core.data.types import INTERACTIONS, TRAINING_INTERACTIONS, get_type  # noqa: F401
from genhoi_core.data.objects import (SPLITS, LibraryObject, get_object, sample_object,  # noqa: F401
                                      split_object_names)
from genhoi_core.data.static_poses import STATIC_KINDS, generate_static_pose  # noqa: F401

__all__ = ["INTERACTIONS", "SPLITS", "STATIC_KINDS", "TRAINING_INTERACTIONS", "get_type",
           "GenerationError", "LibraryObject", "foot_sliding",
           "generate_sequence", "generate_static_pose", "get_object", "physical_checks", "sample_object",
           "split_object_names"]
