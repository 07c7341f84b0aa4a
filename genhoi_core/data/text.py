"""Paraphrased text descriptions of generated interactions.

Every sequence gets several (>= 3) paraphrases naming the action, the object
and, where the script has one, the direction, hand or turn. Static poses
(data/static_poses.py) get the same treatment from :data:`STATIC_TEMPLATES`:
the pose, the object, and the height, side or hand. The first text is a
canonical phrasing; the others vary verbs, word order and detail. Different
interactions always use different verbs, so two actions on the same object
never share a description.
"""

from __future__ import annotations

import numpy as np

MIN_TEXTS = 3


def _turn_word(turn: float) -> str | None:
    if abs(turn) < 1e-6:
        return None
    return "left" if turn > 0 else "right"


def describe(interaction: str, noun: str, params: dict, rng, *, alt_nouns=()) -> list[str]:
    """Paraphrases (>= MIN_TEXTS) for one interaction; params come from the script."""
    o = noun
    alt = [n for n in alt_nouns if n != noun] or [noun]
    o2 = alt[int(rng.integers(len(alt)))]
    walk = params.get("walk_in", False)
    texts: list[str]
    if interaction == "lift_put_down":
        texts = [f"Lift the {o} with both hands and put it back down.",
                 f"Pick up the {o2} using both hands, hold it for a moment, then set it down again.",
                 f"Raise the {o} off the floor and lower it back to the ground.",
                 f"Grab the {o} with two hands, lift it up and place it back where it was."]
        if walk:
            texts.insert(1, f"Walk to the {o}, lift it with both hands and put it back down.")
    elif interaction == "lift_carry":
        turn = _turn_word(params.get("turn", 0.0))
        down = params.get("put_down", False)
        end = " and put it down" if down else ""
        end2 = ", then set it down" if down else ""
        if turn is None:
            texts = [f"Lift the {o} and carry it straight ahead{end}.",
                     f"Pick up the {o2} with both hands and walk forward with it{end2}.",
                     f"Carry the {o} forward while walking{end}.",
                     f"Hold the {o} in both hands and carry it a few steps ahead{end2}."]
        else:
            texts = [f"Lift the {o} and carry it while turning {turn}{end}.",
                     f"Carry the {o2} with both hands and walk in a curve to the {turn}{end2}.",
                     f"Pick up the {o} and walk with it, turning to your {turn}{end2}.",
                     f"Hold the {o} and carry it around to the {turn}{end}."]
    elif interaction == "push":
        turn = _turn_word(params.get("turn", 0.0))
        where = "forward" if turn is None else f"forward and to the {turn}"
        texts = [f"Push the {o} {where}.",
                 f"Put both hands on the {o2} and push it {where} across the floor.",
                 f"Slide the {o} {where} by pushing it with both hands.",
                 f"Walk forward pushing the {o}" + ("." if turn is None else f", veering to the {turn}.")]
    elif interaction == "pull":
        # walking backwards with a positive turn veers to the person's right
        turn = _turn_word(-params.get("turn", 0.0)) if params.get("turn", 0.0) else None
        where = "backwards" if turn is None else f"backwards and to your {turn}"
        texts = [f"Drag the {o} {where}.",
                 f"Pull the {o2} toward you while walking {where}.",
                 f"Grab the {o} with both hands and pull it {where} along the floor.",
                 f"Walk backwards dragging the {o}" + ("." if turn is None else f", curving to your {turn}.")]
    elif interaction == "pick_place":
        hand = params.get("hand", "right")
        d = params.get("direction", "left")
        place = {"left": "to your left", "right": "to your right", "forward": "in front of you"}[d]
        place2 = {"left": "on your left side", "right": "on your right side", "forward": "a bit farther ahead"}[d]
        texts = [f"Pick up the {o} with your {hand} hand and place it {place}.",
                 f"Using your {hand} hand, lift the {o2} and put it down {place2}.",
                 f"Grab the {o} in your {hand} hand and move it {place}.",
                 f"With one hand ({hand}), pick the {o} up and set it down {place}."]
    elif interaction == "rotate":
        angle = params.get("angle", 0.0)
        way = "left" if angle > 0 else "right"
        spin = "counter-clockwise" if angle > 0 else "clockwise"
        deg = int(round(abs(np.degrees(angle)) / 5.0) * 5)
        texts = [f"Rotate the {o} to the {way} on the floor.",
                 f"Hold the {o2} with both hands and turn it {spin}.",
                 f"Turn the {o} about {deg} degrees to the {way} without lifting it.",
                 f"Grab the {o} and twist it {spin} in place."]
    elif interaction in STATIC_TEMPLATES:
        texts = STATIC_TEMPLATES[interaction](o, o2, params)
    else:
        raise ValueError(f"no text templates for interaction {interaction!r}")
    assert len(texts) >= MIN_TEXTS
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
