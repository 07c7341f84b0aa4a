"""The registry of interaction types, by name (see :mod:`.base` for what a type is).

To add a type: write ``genhoi_core/data/types/<name>.py`` with a module-level
``TYPE = InteractionType(...)`` and add the module to ``_MODULES`` below. The
generator, the text paraphrases, the object library's affordances and the
compliance metric all read it from here. Registration order is the order of
:func:`interaction_names` (the generator draws a random type by index into it,
so append, never insert, to keep existing seeds' draws).
"""

from __future__ import annotations

from importlib import import_module

from genhoi_core.data.types.base import InteractionType
from genhoi_core.errors import GenHOIError

_MODULES = ("lift_put_down", "lift_carry", "push", "pull", "pick_place", "rotate",  # the first six
            "lift_overhead", "tip_over", "carry_one_hand", "drag_one_hand", "kick",
            "place_at_height")
_REGISTRY: dict[str, InteractionType] = {}


def register(kind: InteractionType) -> InteractionType:
    """Add ``kind`` under its name (a second type with the same name is refused)."""
    if kind.name in _REGISTRY and _REGISTRY[kind.name] is not kind:
        raise GenHOIError(f"interaction type {kind.name!r} is already registered")
    _REGISTRY[kind.name] = kind
    return kind


def get_type(name: str) -> InteractionType:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise GenHOIError(f"unknown interaction {name!r}; valid: {', '.join(_REGISTRY)}") from None


def interaction_names(*, training_only: bool = False) -> tuple[str, ...]:
    """Every registered type name (``training_only``: those the generator draws at random)."""
    return tuple(n for n, t in _REGISTRY.items() if t.in_training or not training_only)


for _module in _MODULES:
    register(import_module(f"genhoi_core.data.types.{_module}").TYPE)

INTERACTIONS = interaction_names()
TRAINING_INTERACTIONS = interaction_names(training_only=True)

__all__ = ["INTERACTIONS", "TRAINING_INTERACTIONS", "InteractionType", "get_type", "interaction_names", "register"]
