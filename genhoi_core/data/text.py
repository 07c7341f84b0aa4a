"""Paraphrased text descriptions of generated interactions.

The templates of each interaction type live with the type
(:mod:`genhoi_core.data.types`); this module draws the alternative noun and
holds the static poses' templates. Every sequence gets several (>= 3)
paraphrases naming the action, the object and, where the script has one, the direction, hand or turn. Static poses
(data/static_poses.py) get the same treatment from :data:`STATIC_TEMPLATES`:
the pose, the object, and the height, side or hand. The first text is a
canonical phrasing; the others vary verbs, word order and detail. Different
interactions always use different verbs, so two actions on the same object
never share a description.
"""

from __future__ import annotations

from genhoi_core.data.types import INTERACTIONS, get_type

MIN_TEXTS = 3


def describe(interaction: str, noun: str, params: dict, rng, *, alt_nouns=()) -> list[str]:
    """Paraphrases (>= MIN_TEXTS) for one interaction; params come from the script."""
    o = noun
    alt = [n for n in alt_nouns if n != noun] or [noun]
    o2 = alt[int(rng.integers(len(alt)))]
    texts: list[str]
    if interaction in INTERACTIONS:
        texts = get_type(interaction).texts(o, o2, params)
    elif interaction in STATIC_TEMPLATES:
        texts = STATIC_TEMPLATES[interaction](o, o2, params)
    else:
        raise ValueError(f"no text templates for interaction {interaction!r}")
    if len(texts) < MIN_TEXTS:
        raise ValueError(f"{interaction!r} has {len(texts)} text templates, fewer than {MIN_TEXTS}")
    return texts


# --- static (single-frame) poses ---------------------------------------------------------
# Verbs of a held pose ("hold", "keep", "crouch", "lean", "stand") differ from the
# sequences' action verbs, so a static pose never shares a text with a sequence.

_LEVEL_WORDS = {"knee": "at knee height", "waist": "at waist height", "chest": "at chest height"}
_WHERE_WORDS = {"front": "in front of you", "left": "off to your left", "right": "off to your right"}
_NEAR_WORDS = {"front": "in front of you", "left": "to your left", "right": "to your right"}


def _static_hold(o, o2, params):
    lvl, where = _LEVEL_WORDS[params["level"]], _WHERE_WORDS[params["where"]]
    return [f"Hold the {o} {where} with both hands {lvl}.",
            f"Stand still and keep the {o2} raised {lvl}, {where}.",
            f"Grip the {o} with both hands and hold it {lvl} {where}.",
            f"Keep the {o} up {lvl} using both hands."]


def _static_hold_one_hand(o, o2, params):
    hand, lvl = params["hand"], _LEVEL_WORDS[params["level"]]
    where = "in front of you" if params["where"] == "front" else f"at your {hand} side"
    return [f"Hold the {o} in your {hand} hand {lvl}, {where}.",
            f"With your {hand} hand, keep the {o2} raised {lvl} {where}.",
            f"Stand holding the {o} {where} in one hand ({hand}) {lvl}.",
            f"Grip the {o} with only your {hand} hand and hold it {lvl}."]


def _static_touch_floor(o, o2, params):
    hands = "both hands" if params["hand"] == "both" else f"your {params['hand']} hand"
    return [f"Crouch down and touch the {o} on the floor with {hands}.",
            f"Squat and put {hands} on the {o2} lying on the ground.",
            f"Bend down to the {o} and rest {hands} on it.",
            f"Reach down with {hands} to the {o} on the floor."]


def _static_push_pose(o, o2, params):
    return [f"Stand with both palms pressed against the {o}.",
            f"Lean on the {o2} with both hands, ready to push it.",
            f"Place both hands flat on the front of the {o}.",
            f"Brace yourself against the {o} with both hands."]


def _static_stand_near(o, o2, params):
    where = _NEAR_WORDS[params["direction"]]
    return [f"Stand next to the {o} without touching it, with it {where}.",
            f"Stand still with the {o2} on the floor {where}.",
            f"Wait beside the {o}, keeping your hands off it.",
            f"Stay near the {o} {where} but do not touch it."]


STATIC_TEMPLATES = {  # static pose kind -> (noun, alternative noun, params) -> paraphrases
    "hold": _static_hold,
    "hold_one_hand": _static_hold_one_hand,
    "touch_floor": _static_touch_floor,
    "push_pose": _static_push_pose,
    "stand_near": _static_stand_near,
}
