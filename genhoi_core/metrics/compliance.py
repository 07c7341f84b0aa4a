"""Text compliance: did the object and the body do what the text asked?

Each interaction type of the generator (:mod:`genhoi_core.data.types`) carries a
rule on the object and body trajectories, built from the predicates below
(``lifted``, ``slid_on_floor``, ``turned``...). :func:`text_compliance` finds the
type a text asks for through the text encoder -- the nearest paraphrase of every
type's paraphrase set by cosine similarity of embeddings, not a keyword list --
and applies that type's rule to the sequence.

All lengths are metres, angles degrees; a sequence's frames are its own (any fps).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from genhoi_core import skeleton
from genhoi_core.errors import GenHOIError
from genhoi_core.text.sides import SIDES, named_side

__all__ = ["ComplianceCheck", "TextClassifier", "all_of", "text_compliance"]

LIFT_MIN_M = 0.15  # m; "lift": the object's lowest point rises at least this
LIFT_ASKED_M = LIFT_MIN_M + 0.03  # m; the lift finishing gives a held object where the text asks for one
PUSH_MIN_M = 0.2  # m; "push"/"pull"/"drag": the object travels at least this on the floor
CARRY_MIN_M = 0.3  # m; "carry": the lifted object travels at least this horizontally
PLACE_MIN_M = 0.1  # m; "pick and place": the object ends at least this far from its start
PLACE_ASKED_M = PLACE_MIN_M + 0.05  # m; where finishing sets down an object the text places elsewhere (at least)
TURN_MIN_DEG = 30.0  # deg; "rotate": the object's yaw changes at least this
TIP_MIN_DEG = 45.0  # deg; "tip over": the face on the floor changes by at least this (a box's faces: 90)
ON_FLOOR_M = 0.03  # m; an object whose lowest point is below this is on the floor
LIFTED_M = 0.05  # m; ...and above this it is off the floor
AT_REST_M = 0.005  # m per frame; an object moving less than this over the last frames is at rest
REST_FRAMES = 5  # frames at the end that must be at rest
FOOT_REACH_M = 0.08  # m; a foot joint this close to the object surface touches it (toe/ankle joints
#   sit inside the foot, a few cm above the sole)
HAND_REACH_M = 0.05  # m; a hand joint this close to the surface touches it (the CHOIS contact rule)
MOVE_AFTER_M = 0.15  # m; "kick": the object moves at least this after the foot reached it
_ENCODE_CHUNK = 512  # texts per encoder call (an encoder's in-memory cache need not hold a whole table)
_MAX_VERTICES = 1500  # mesh vertices used for the lowest point (a subsample keeps this cheap)
_SURFACE_SAMPLES = 2048  # surface points for joint-to-surface distances (~1 cm spacing on a 0.5 m box)
_FOOT_JOINTS = (skeleton.LEFT_ANKLE, skeleton.RIGHT_ANKLE, skeleton.LEFT_FOOT, skeleton.RIGHT_FOOT)
_HAND_JOINTS = (skeleton.LEFT_HAND, skeleton.RIGHT_HAND)
_HEAD = skeleton.JOINT_NAMES.index("head")  # SMPL joint 15


@dataclass(frozen=True)
class ComplianceCheck:
    passed: bool
    reason: str  # what was measured, e.g. "lowest point rose 0.32 m (>= 0.15)"

    def __bool__(self) -> bool:
        return self.passed


Rule = Callable[[object], ComplianceCheck]  # HOISequence -> ComplianceCheck


# --- trajectory features ---------------------------------------------------------------------

def _vertices(seq) -> np.ndarray:
    if seq.object_mesh is None:
        raise GenHOIError("text compliance needs the sequence's object_mesh")
    v = np.asarray(seq.object_mesh.vertices, np.float64)
    if len(v) > _MAX_VERTICES:
        v = v[np.linspace(0, len(v) - 1, _MAX_VERTICES).astype(int)]
    return v


def lowest_point(seq) -> np.ndarray:
    """(T,) height of the object's lowest vertex per frame, m."""
    rot = np.asarray(seq.object_rot, np.float64)
    pos = np.asarray(seq.object_pos, np.float64)
    return np.einsum("tij,nj->tni", rot, _vertices(seq))[..., 2].min(axis=1) + pos[:, 2]


def surface_distance(seq, joints: Sequence[int]) -> np.ndarray:
    """(T, len(joints)) distance of body joints to the nearest object vertex, m (vertex-sampled)."""
    rot = np.asarray(seq.object_rot, np.float64)
    pos = np.asarray(seq.object_pos, np.float64)
    local = np.einsum("tji,tkj->tki", rot, np.asarray(seq.joints, np.float64)[:, list(joints)] - pos[:, None])
    from scipy.spatial import cKDTree

    mesh = seq.object_mesh
    surface = np.concatenate([np.asarray(mesh.sample_surface(_SURFACE_SAMPLES, seed=0), np.float64), _vertices(seq)])
    dist, _ = cKDTree(surface).query(local.reshape(-1, 3))
    return dist.reshape(local.shape[:2])


def _yaw_change_deg(seq) -> np.ndarray:
    rot = np.asarray(seq.object_rot, np.float64)
    rel = np.einsum("tij,kj->tik", rot, rot[0])  # R_t R_0^T
    return np.degrees(np.abs(np.arctan2(rel[:, 1, 0], rel[:, 0, 0])))


def _at_rest(seq) -> bool:
    pos = np.asarray(seq.object_pos, np.float64)[-REST_FRAMES - 1:]
    return bool(np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(initial=0.0) < AT_REST_M)


# --- rule predicates (each returns a Rule) ---------------------------------------------------

def all_of(*rules: Rule) -> Rule:
    def rule(seq) -> ComplianceCheck:
        checks = [r(seq) for r in rules]
        return ComplianceCheck(all(checks), "; ".join(c.reason for c in checks))
    return rule


def lifted(min_rise_m: float = LIFT_MIN_M) -> Rule:
    def rule(seq):
        low = lowest_point(seq)
        rise = float(low.max() - low[0])
        return ComplianceCheck(rise >= min_rise_m, f"lowest point rose {rise:.2f} m (>= {min_rise_m})")
    return rule


def ends_on_floor() -> Rule:
    def rule(seq):
        end = float(lowest_point(seq)[-1])
        ok = abs(end) < ON_FLOOR_M and _at_rest(seq)
        return ComplianceCheck(ok, f"ends {end:.3f} m above the floor, {'at rest' if _at_rest(seq) else 'moving'}")
    return rule


def stays_on_floor() -> Rule:
    def rule(seq):
        high = float(lowest_point(seq).max())
        return ComplianceCheck(high < ON_FLOOR_M, f"lowest point at most {high:.3f} m up (< {ON_FLOOR_M})")
    return rule


def carried(min_travel_m: float = CARRY_MIN_M) -> Rule:
    def rule(seq):
        low = lowest_point(seq)
        pos = np.asarray(seq.object_pos, np.float64)
        off = np.linalg.norm(pos[:, :2] - pos[0, :2], axis=-1)[low > LIFTED_M]
        travel = float(off.max(initial=0.0))
        return ComplianceCheck(travel >= min_travel_m, f"carried {travel:.2f} m off the floor (>= {min_travel_m})")
    return rule


def slid_on_floor(min_travel_m: float = PUSH_MIN_M) -> Rule:
    def rule(seq):
        pos = np.asarray(seq.object_pos, np.float64)
        travel = float(np.linalg.norm(pos[-1, :2] - pos[0, :2]))
        high = float(lowest_point(seq).max())
        ok = travel >= min_travel_m and high < ON_FLOOR_M
        return ComplianceCheck(ok, f"travelled {travel:.2f} m (>= {min_travel_m}) with the lowest point at most "
                                   f"{high:.3f} m up")
    return rule


def _away_component(seq) -> float:
    pos = np.asarray(seq.object_pos, np.float64)
    body_to_obj = pos[0, :2] - np.asarray(seq.root_pos, np.float64)[0, :2]
    return float(np.dot(pos[-1, :2] - pos[0, :2], body_to_obj / max(np.linalg.norm(body_to_obj), 1e-9)))


def moved_away_from_body() -> Rule:
    def rule(seq):
        away = _away_component(seq)
        return ComplianceCheck(away > 0.0, f"moved {away:+.2f} m away from where the person stood")
    return rule


def moved_toward_body() -> Rule:
    def rule(seq):
        away = _away_component(seq)
        return ComplianceCheck(away < 0.0, f"moved {-away:+.2f} m toward where the person stood")
    return rule


def displaced(min_m: float = PLACE_MIN_M) -> Rule:
    def rule(seq):
        pos = np.asarray(seq.object_pos, np.float64)
        d = float(np.linalg.norm(pos[-1, :2] - pos[0, :2]))
        return ComplianceCheck(d >= min_m, f"ends {d:.2f} m from its start (>= {min_m})")
    return rule


def turned(min_deg: float = TURN_MIN_DEG) -> Rule:
    def rule(seq):
        yaw = float(_yaw_change_deg(seq).max())
        return ComplianceCheck(yaw >= min_deg, f"yaw changed up to {yaw:.0f} deg (>= {min_deg:.0f})")
    return rule


def tipped(min_deg: float = TIP_MIN_DEG) -> Rule:
    """The face on the floor changed: the object-frame down direction turned by >= min_deg."""
    def rule(seq):
        rot = np.asarray(seq.object_rot, np.float64)
        down0, down1 = rot[0].T @ np.array([0, 0, -1.0]), rot[-1].T @ np.array([0, 0, -1.0])
        angle = float(np.degrees(np.arccos(np.clip(down0 @ down1, -1.0, 1.0))))
        return ComplianceCheck(angle >= min_deg, f"face on the floor turned {angle:.0f} deg (>= {min_deg:.0f})")
    return rule


def above_head() -> Rule:
    def rule(seq):
        gap = np.asarray(seq.object_pos, np.float64)[:, 2] - np.asarray(seq.joints, np.float64)[:, _HEAD, 2]
        best = float(gap.max())
        return ComplianceCheck(best > 0.0, f"object centre up to {best:+.2f} m above the head joint")
    return rule


def ends_raised(min_m: float) -> Rule:
    """The object ends at rest with its lowest point ``min_m`` or more up, and no hand holds it (put there)."""
    def rule(seq):
        end = float(lowest_point(seq)[-1])
        held = bool((np.asarray(seq.contacts)[-1, :2] > 0.5).any())
        ok = end >= min_m and _at_rest(seq) and not held
        return ComplianceCheck(ok, f"ends with its lowest point {end:.2f} m up (>= {min_m}), "
                                   f"{'at rest' if _at_rest(seq) else 'moving'}, {'held' if held else 'let go'}")
    return rule


def _hands_touching(seq) -> np.ndarray:
    """(2,) bool: the left / right hand joint comes within HAND_REACH_M of the surface at some frame."""
    return (surface_distance(seq, _HAND_JOINTS) < HAND_REACH_M).any(axis=0)


def _named_hand_check(text: str, touching: np.ndarray) -> ComplianceCheck:
    side = named_side(text, "hand")
    if side is None:
        return ComplianceCheck(True, "no hand named")
    named = SIDES.index(side)
    used = ", ".join(s for s, t in zip(SIDES, touching) if t) or "none"
    return ComplianceCheck(bool(touching[named] and not touching[1 - named]),
                           f"hand touching: {used} (the text names the {side})")


def one_hand() -> Rule:
    """Exactly one hand touches the object at some frame, and the other never does; it is the hand the
    text names, when it names one (:func:`~genhoi_core.text.sides.named_side`)."""
    def rule(seq):
        touching = _hands_touching(seq)
        named = _named_hand_check(seq.text, touching)
        return ComplianceCheck(int(touching.sum()) == 1 and named.passed,
                               f"hands touching: {int(touching.sum())} (one); {named.reason}")
    return rule


def named_hand() -> Rule:
    """The hand the text names touches the object and the other never does; passes a text that names none."""
    def rule(seq):
        return _named_hand_check(seq.text, _hands_touching(seq))
    return rule


def named_foot() -> Rule:
    """The foot the text names reaches the object, and no later than the other; passes a text that names none."""
    def rule(seq):
        side = named_side(seq.text, "foot")
        if side is None:
            return ComplianceCheck(True, "no foot named")
        near = surface_distance(seq, _FOOT_JOINTS) < FOOT_REACH_M  # (T, 4): left/right ankle, left/right toe
        first = [int(np.argmax(near[:, [k, k + 2]].any(axis=1))) if near[:, [k, k + 2]].any() else None
                 for k in range(2)]
        named = SIDES.index(side)
        other = first[1 - named]
        ok = first[named] is not None and (other is None or first[named] <= other)
        reached = ", ".join(f"{s} at frame {f}" for s, f in zip(SIDES, first) if f is not None) or "no foot"
        return ComplianceCheck(ok, f"foot reaching first: {reached} (the text names the {side})")
    return rule


def foot_reaches_then_moves(min_move_m: float = MOVE_AFTER_M) -> Rule:
    """A foot joint reaches the object, and the object moves at least min_move_m after that frame."""
    def rule(seq):
        near = (surface_distance(seq, _FOOT_JOINTS) < FOOT_REACH_M).any(axis=1)
        if not near.any():
            return ComplianceCheck(False, "no foot reaches the object")
        first = int(np.argmax(near))
        pos = np.asarray(seq.object_pos, np.float64)
        moved = float(np.linalg.norm(pos[first:, :2] - pos[first, :2], axis=-1).max())
        return ComplianceCheck(moved >= min_move_m, f"a foot reaches it at frame {first}, then it moves "
                                                    f"{moved:.2f} m (>= {min_move_m})")
    return rule


# --- which type a text asks for --------------------------------------------------------------

class TextClassifier:
    """Nearest paraphrase set: the registered type whose prototype text embedding is closest (cosine)."""

    def __init__(self, encoder, *, interactions: Sequence[str] | None = None, second_reading: bool = True):
        from genhoi_core.data.types import get_type, interaction_names

        names = tuple(interactions) if interactions is not None else interaction_names()
        texts, owners = [], []
        for name in names:
            proto = get_type(name).prototype_texts()
            texts += proto
            owners += [name] * len(proto)
        self.encoder = encoder
        self.second_reading = second_reading  # off: the text as written only (the ablation of classify's second reading)
        self.owners = np.array(owners)
        self.prototypes = self._normalised(texts)

    def _normalised(self, texts) -> np.ndarray:
        texts = list(texts)
        chunks = [self.encoder.encode(texts[i:i + _ENCODE_CHUNK]).detach().cpu().numpy()
                  for i in range(0, len(texts), _ENCODE_CHUNK)]
        emb = np.concatenate(chunks).astype(np.float64) if chunks else np.zeros((0, 1))
        return emb / np.maximum(np.linalg.norm(emb, axis=-1, keepdims=True), 1e-12)

    def classify(self, texts: Sequence[str], *, nouns: Sequence[str] = ()) -> list[str]:
        """The type of each text. ``nouns``: the object's names, replaced by "object" first.

        MiniLM weighs nouns heavily ("Drag the trash can along..." is 0.61 from "Drag the box
        along...", and "Lift the lamp with both hands and put it back down" is nearer an overhead
        lift than a lift and put down), so a known object noun is neutralised before the lookup;
        without one, the text is read twice, as written and with its first noun phrase as
        "object" (:func:`first_noun_as_object`), and the two cosine similarities are averaged.
        """
        texts = [_neutral_noun(t, nouns) for t in texts]
        embedded = self._normalised(texts)
        if self.second_reading:
            embedded = 0.5 * (embedded + self._normalised([first_noun_as_object(t) for t in texts]))
        sim = embedded @ self.prototypes.T
        return [str(self.owners[i]) for i in sim.argmax(axis=1)]


def _neutral_noun(text: str, nouns: Sequence[str]) -> str:
    for noun in sorted(set(nouns), key=len, reverse=True):
        text = re.sub(rf"\b{re.escape(noun)}\b", "object", text, flags=re.IGNORECASE)
    return text


# Words that end the object's noun phrase ("the trash can| along beside you"): prepositions,
# particles and adverbs of the prompts' grammar, not action words.
_PHRASE_ENDS = (
    "with and to up over along across back around in on off so onto away forward forwards behind beside at "
    "into toward towards by from a an down out aside then briefly high closer single-handed there ahead "
    "sideways while as using above below under beneath near next past through between against upright flat "
    "again for just only").split()
_FIRST_NOUN = re.compile(r"\b(the|a|an|this|that)\s+([a-z][a-z\- ]*?)(?=\s+(?:" + "|".join(_PHRASE_ENDS)
                         + r")\b|[,.;:!?]|$)", re.IGNORECASE)


def first_noun_as_object(text: str) -> str:
    """``text`` with its first noun phrase after an article ("the", "a", "this"...) read as "object":
    "Lift the lamp with both hands" -> "Lift the object with both hands"."""
    return _FIRST_NOUN.sub(lambda m: f"{m.group(1)} object", text, count=1)


@dataclass(frozen=True)
class ComplianceResult:
    interaction: str  # the type the text asks for
    passed: bool
    reason: str


def text_compliance(seq, *, interaction: str | None = None, classifier: TextClassifier | None = None,
                    text: str | None = None) -> ComplianceResult:
    """Whether ``seq`` does what its text (or ``text``) asks; ``interaction`` skips the text lookup."""
    from genhoi_core.data.types import get_type

    if interaction is None:
        if classifier is None:
            raise GenHOIError("text_compliance needs an interaction name or a TextClassifier")
        interaction = classifier.classify([text if text is not None else seq.text])[0]
    check = get_type(interaction).compliance(seq)
    return ComplianceResult(interaction=interaction, passed=check.passed, reason=check.reason)
