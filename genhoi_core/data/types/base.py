"""What one interaction type of the procedural generator is made of.

An :class:`InteractionType` bundles everything that differs between types, so a
new type is one module under ``genhoi_core/data/types/`` plus one line in
``types/__init__.py``:

* ``script(obj, limbs, rng, T) -> Script``: the object trajectory, body path,
  grasps and contact intervals (machinery in :mod:`genhoi_core.data.interactions`);
* ``texts(noun, alt_noun, params) -> list[str]``: >= 3 paraphrases that name the
  action with this type's own verbs;
* ``supports(obj) -> bool``: whether a library object can take this type;
* ``compliance(seq) -> ComplianceCheck``: the rule that says whether a sequence
  did what the text asked (:mod:`genhoi_core.metrics.compliance`);
* ``stays_on_floor``: the text keeps the object on the floor (push, drag, turn, kick): the
  pipeline's finishing stage then never lifts it, however ContactDM's path rises;
* ``moved_by_hands``: a hand moves the object (not a foot, as in a kick);
* ``lift_min_m``: how high the text lifts the object (pick up, carry, lift): the finishing stage
  raises a held object at least this far;
* ``place_min_m``: how far the text moves the object it puts down elsewhere (pick and place): the
  finishing stage sets a held, lifted object down at least this far from where it took it;
* ``tips_over``: the hands tip the object over a bottom edge (the finishing stage turns it
  until it lands on another face);
* ``places_on_support``: the hands put the object up on a raised support (a shelf, a table): the
  finishing stage sets the last lifted phase down on a box it adds to the scene under it;
* ``one_hand``: one hand holds the object (the finishing stage gives it the labels of both);
* ``physics_checked``: the generator replays each sequence of the type in MuJoCo
  (:func:`genhoi_core.simulation.check_plausibility`) and tries the next attempt
  when the check fails;
* ``prototypes``: script-parameter sets whose texts (with a generic noun) form
  the type's paraphrase set, which the compliance metric matches a free text
  against through the text encoder; ``phrases`` add short, free paraphrases with
  more verbs (``{o}`` is the noun) that a user might type instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

GENERIC_NOUNS = ("object", "box", "chair")  # nouns of the prototype texts (a library-wide mix)


@dataclass(frozen=True)
class InteractionType:
    name: str
    summary: str  # one line: what happens
    script: Callable  # (LibraryObject, Limbs, rng, T) -> interactions.Script
    texts: Callable  # (noun, alt_noun, params) -> list[str]
    supports: Callable  # (LibraryObject) -> bool
    compliance: Callable  # (HOISequence) -> metrics.compliance.ComplianceCheck
    prototypes: tuple = field(default_factory=lambda: ({},))  # params dicts for the paraphrase set
    phrases: tuple = ()  # short free paraphrases, "{o}" for the noun; paraphrase set only, not sequence texts
    in_training: bool = True  # drawn by generate_sequence(interaction=None) / genhoi data build
    # The generator keeps a sequence of this type only if genhoi's MuJoCo check passes it: where the
    # object moves free of any grasp (a kick), whether it stops where the script says only physics can tell.
    physics_checked: bool = False
    # The object never leaves the floor in this type: the finishing stage keeps it there (a hand
    # dragging a crate at hip height is a drag, not a lift, whatever ContactDM's path does).
    stays_on_floor: bool = False
    # The hands move the object (False: a foot does, a kick): typed retrieval then also offers motions
    # made for an object of the user's height, since a hand holds an object at the object's own height.
    moved_by_hands: bool = True
    # m; the text lifts the object at least this high (its lowest point above the floor): a held phase of
    # the finishing stage raises it that far where ContactDM's path stays lower. 0: no lift asked.
    lift_min_m: float = 0.0
    # One hand holds the object (a one-hand carry or drag): the finishing stage gives a phase that ContactDM
    # labels with both hands to one of them, the one the text names or else the one labelled longer.
    one_hand: bool = False
    # m; the text puts the object down elsewhere, at least this far from where it was taken (pick and place):
    # a held phase of the finishing stage that lifts it and sets it down moves it that far where ContactDM's
    # path puts it down nearer. 0: not asked.
    place_min_m: float = 0.0
    # The text tips the object over onto another face: the finishing stage turns it over its bottom edge
    # away from the body while the hands hold it (genhoi_core.stages.tipping), until it lands.
    tips_over: bool = False
    # The text puts the object up on a raised support (a shelf, a ledge, a table): the finishing stage sets
    # its last lifted phase down on a box of the asked height that it adds to the scene under the object.
    places_on_support: bool = False

    def prototype_texts(self) -> list[str]:
        """The type's paraphrase set: every text of every prototype, with GENERIC_NOUNS."""
        out = []
        for params in self.prototypes:
            for noun in GENERIC_NOUNS:
                out += self.texts(noun, noun, params)
        out += [phrase.format(o=noun) for phrase in self.phrases for noun in GENERIC_NOUNS]
        return list(dict.fromkeys(out))


def turn_word(turn: float) -> str | None:
    """'left' for a positive (counter-clockwise) turn, 'right' for a negative one, None for straight."""
    if abs(turn) < 1e-6:
        return None
    return "left" if turn > 0 else "right"


def base_affordance(name: str) -> Callable:
    """``supports`` of the first six types: the object library's own per-category table lists them."""
    return lambda obj: name in obj.base_interactions


def liftable(name: str) -> Callable:
    """``base_affordance`` for the lifting types, less objects too tall to lift LIFT_MIN_M below the face."""
    from genhoi_core.data.interactions import TOP_MAX
    from genhoi_core.metrics.compliance import LIFT_MIN_M

    return lambda obj: name in obj.base_interactions and float(obj.extent[2]) + LIFT_MIN_M <= TOP_MAX
