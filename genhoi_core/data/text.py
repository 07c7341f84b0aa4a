"""Paraphrased text descriptions of generated interactions.

Every sequence gets several (>= 3) paraphrases naming the action, the object
and, where the script has one, the direction, hand or turn. The first text is a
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
    else:
        raise ValueError(f"no text templates for interaction {interaction!r}")
    assert len(texts) >= MIN_TEXTS
    return texts
