"""The poses of the synthetic humans (:mod:`.anny`): anatomical joint limits, the pose
families (standing, crouching, arms raised, ...) and their samplers, and the mixture a dataset
draws families from. NumPy only: a family is a function of a seeded generator that returns the
per-joint ranges it overrides and a record of what it drew."""
from __future__ import annotations

import numpy as np


#: Joint -> per-axis anatomical limits in degrees, for the LEFT side (bones ``*.L``; a
#: ``*.R`` bone uses the mirrored ranges). Rotations are anny's "local-ref" deltas: a rotation
#: vector in world-aligned axes of the rest pose (anny frame: x to the body's left, y to its
#: back, z up). Measured signs: +x flexes the spine and neck forward, extends hip and shoulder
#: (moves thigh / upper arm backwards; -x flexes them: arm forward and up, thigh forward),
#: flexes the knee, plantar-flexes the ankle; +y adducts a left hip or shoulder (towards the
#: body; -y abducts: the arm goes out and up); z twists about the vertical. The elbow is a
#: hinge about its rest axis (upper arm x forearm), ``"hinge"``; +hinge flexes. Spine and neck
#: ranges are for the whole chain, split evenly over its bones. anny's rest pose is an A-pose
#: (upper arm ~48 deg from the body, elbow ~42 deg flexed), so shoulder abduction -130 puts the
#: arm vertical above the head (~178 deg from the body) and hinge -40 straightens the elbow.
#: Every sampled angle (any family, any ``--pose-scale`` <= 1) lies within these.
JOINT_LIMITS = {
    "spine04": {"x": (-30, 75), "y": (-35, 35), "z": (-45, 45), "chain": 4},
    "spine03": {"x": (-30, 75), "y": (-35, 35), "z": (-45, 45), "chain": 4},
    "spine02": {"x": (-30, 75), "y": (-35, 35), "z": (-45, 45), "chain": 4},
    "spine01": {"x": (-30, 75), "y": (-35, 35), "z": (-45, 45), "chain": 4},
    "neck01": {"x": (-40, 50), "y": (-35, 35), "z": (-70, 70), "chain": 3},
    "neck02": {"x": (-40, 50), "y": (-35, 35), "z": (-70, 70), "chain": 3},
    "head": {"x": (-40, 50), "y": (-35, 35), "z": (-70, 70), "chain": 3},
    "clavicle.L": {"x": (-15, 15), "y": (-30, 5), "z": (-15, 15)},
    "clavicle.R": {"x": (-15, 15), "y": (-30, 5), "z": (-15, 15)},
    "upperarm01.L": {"x": (-170, 50), "y": (-130, 40), "z": (-80, 60)},
    "upperarm01.R": {"x": (-170, 50), "y": (-130, 40), "z": (-80, 60)},
    "lowerarm01.L": {"hinge": (-40, 100)},
    "lowerarm01.R": {"hinge": (-40, 100)},
    "wrist.L": {"x": (-60, 60), "y": (-20, 20), "z": (-30, 30)},
    "wrist.R": {"x": (-60, 60), "y": (-20, 20), "z": (-30, 30)},
    "upperleg01.L": {"x": (-120, 25), "y": (-45, 20), "z": (-40, 85)},
    "upperleg01.R": {"x": (-120, 25), "y": (-45, 20), "z": (-40, 85)},
    "lowerleg01.L": {"x": (0, 140), "z": (-8, 8)},
    "lowerleg01.R": {"x": (0, 140), "z": (-8, 8)},
    "foot.L": {"x": (-30, 45), "y": (-20, 20), "z": (-20, 20)},
    "foot.R": {"x": (-30, 45), "y": (-20, 20), "z": (-20, 20)},
}


_AXES = ("x", "y", "z", "hinge")


#: the "free" family's per-axis ranges (generator version 2's, everything uniform): also,
#: times :data:`JITTER`, the distribution of every joint a family does not set
FREE_RANGES = {
    "spine": {"x": (-20, 45), "y": (-25, 25), "z": (-35, 35)},
    "neck": {"x": (-30, 40), "y": (-25, 25), "z": (-50, 50)},
    "clavicle": {"x": (-10, 10), "y": (-15, 5), "z": (-10, 10)},
    "upperarm01": {"x": (-100, 40), "y": (-100, 30), "z": (-35, 35)},
    "lowerarm01": {"hinge": (-35, 100)},
    "wrist": {"x": (-40, 40), "y": (-15, 15), "z": (-25, 25)},
    "upperleg01": {"x": (-90, 20), "y": (-30, 12), "z": (-30, 30)},
    "lowerleg01": {"x": (0, 120), "z": (-8, 8)},
    "foot": {"x": (-20, 35), "y": (-15, 15), "z": (-15, 15)},
}


#: scale of the free ranges on the joints a family leaves alone
JITTER = 0.4


def _group(joint: str) -> str:
    """FREE_RANGES key of a joint: spine01..04 -> spine, neck01/02/head -> neck, else the
    bone name without its side."""
    if joint.startswith("spine"):
        return "spine"
    if joint.startswith("neck") or joint == "head":
        return "neck"
    return joint.split(".")[0]


def _sides(rng, p_both: float):
    """Both sides with probability ``p_both``, else one side at random."""
    if rng.uniform() < p_both:
        return ("L", "R")
    return ("L",) if rng.uniform() < 0.5 else ("R",)


def _signed(rng, lo: float, hi: float):
    """(lo, hi) or (-hi, -lo) with equal chance (a range for either direction)."""
    return (lo, hi) if rng.uniform() < 0.5 else (-hi, -lo)


def _family_arms_raised(rng):
    """One or both arms above the head (abducted 143-178 deg from the body), elbows mostly
    straight; the clavicle elevated."""
    sides = _sides(rng, 0.6)
    o = {}
    for s in sides:
        o[f"upperarm01.{s}"] = {"x": (-40, 15), "y": (-130, -100), "z": (-20, 20)}
        o[f"clavicle.{s}"] = {"x": (-10, 10), "y": (-30, -10), "z": (-10, 10)}
        o[f"lowerarm01.{s}"] = {"hinge": (-40, 30)}
    return o, {"sides": list(sides)}


def _family_arms_forward(rng):
    """One or both arms flexed forward (60-110 deg), brought in towards the front."""
    sides = _sides(rng, 0.6)
    o = {}
    for s in sides:
        o[f"upperarm01.{s}"] = {"x": (-110, -60), "y": (0, 40), "z": (-15, 15)}
        o[f"lowerarm01.{s}"] = {"hinge": (-40, 80)}
    return o, {"sides": list(sides)}


def _family_crouch(rng):
    """Squat: hips flexed 80-120, knees 100-140, ankles dorsiflexed, torso leaning forward."""
    o = {f"spine0{i}": {"x": (10, 50)} for i in range(1, 5)}
    for s in "LR":
        o[f"upperleg01.{s}"] = {"x": (-120, -80), "y": (-35, 0), "z": (-15, 15)}
        o[f"lowerleg01.{s}"] = {"x": (100, 140), "z": (-5, 5)}
        o[f"foot.{s}"] = {"x": (-30, 0), "y": (-10, 10), "z": (-10, 10)}
    return o, {}


def _family_kneel(rng):
    """Kneeling on both knees (thighs upright, shins back), or on one knee with the other foot
    planted forward."""
    o = {f"spine0{i}": {"x": (-10, 30)} for i in range(1, 5)}
    both = rng.uniform() < 0.5
    front = "L" if rng.uniform() < 0.5 else "R"
    for s in "LR":
        if both or s != front:
            o[f"upperleg01.{s}"] = {"x": (-15, 10), "y": (-15, 5), "z": (-10, 10)}
            o[f"lowerleg01.{s}"] = {"x": (100, 125), "z": (-5, 5)}  # shin ~level: on the knee
            o[f"foot.{s}"] = {"x": (10, 45), "y": (-10, 10), "z": (-10, 10)}
        else:
            o[f"upperleg01.{s}"] = {"x": (-95, -75), "y": (-25, 5), "z": (-10, 10)}
            o[f"lowerleg01.{s}"] = {"x": (75, 100), "z": (-5, 5)}  # shin ~upright: foot down
            o[f"foot.{s}"] = {"x": (-20, 10), "y": (-10, 10), "z": (-10, 10)}
    return o, {"kneel": "both" if both else "one", "front": None if both else front}


def _family_leg_lifted(rng):
    """One thigh lifted forward (hip flexed 40-100 deg), knee bent 10-120."""
    s = "L" if rng.uniform() < 0.5 else "R"
    o = {f"upperleg01.{s}": {"x": (-100, -40), "y": (-30, 5), "z": (-20, 20)},
         f"lowerleg01.{s}": {"x": (10, 120), "z": (-5, 5)}}
    return o, {"sides": [s]}


def _family_torso(rng):
    """Torso turned 20-45 deg about the vertical (either way), and bent forward (0-70) or to
    a side (15-35); the head turning along."""
    twist = _signed(rng, 20, 45)
    if rng.uniform() < 0.5:
        spine = {"x": (0, 70), "y": (-10, 10), "z": twist}
    else:
        spine = {"x": (-10, 30), "y": _signed(rng, 15, 35), "z": twist}
    o = {f"spine0{i}": spine for i in range(1, 5)}
    o.update({j: {"x": (-20, 30), "y": (-20, 20), "z": (-50, 50)}
              for j in ("neck01", "neck02", "head")})
    return o, {}


def _family_stand(rng):
    """Standing at ease, as in most scans: arms hanging 10-38 deg from the body (the rest
    pose holds them at ~48), elbows nearly straight, legs straight and a little apart, the
    spine and head near upright. Every joint is set (no free jitter)."""
    o = {f"spine0{i}": {"x": (-8, 15), "y": (-8, 8), "z": (-12, 12)} for i in range(1, 5)}
    o.update({j: {"x": (-15, 20), "y": (-10, 10), "z": (-25, 25)}
              for j in ("neck01", "neck02", "head")})
    for s in "LR":
        o[f"clavicle.{s}"] = {"x": (-5, 5), "y": (-8, 3), "z": (-5, 5)}
        o[f"upperarm01.{s}"] = {"x": (-25, 15), "y": (10, 38), "z": (-20, 20)}
        o[f"lowerarm01.{s}"] = {"hinge": (-40, 0)}
        o[f"wrist.{s}"] = {"x": (-20, 20), "y": (-10, 10), "z": (-15, 15)}
        o[f"upperleg01.{s}"] = {"x": (-15, 10), "y": (-12, 8), "z": (-15, 15)}
        o[f"lowerleg01.{s}"] = {"x": (0, 15), "z": (-3, 3)}
        o[f"foot.{s}"] = {"x": (-10, 15), "y": (-8, 8), "z": (-10, 10)}
    return o, {}


def _family_swing(rng):
    """Walking swing (as in FAUST's pose 8): one arm swung forward (lifted 35-90 deg about x,
    turned ahead 25-60 about the vertical), the other
    extended back 15-45, elbows nearly straight; the leg opposite the forward arm a short
    stride forward, the other back."""
    front = "L" if rng.uniform() < 0.5 else "R"
    back = "R" if front == "L" else "L"
    o = {f"upperarm01.{front}": {"x": (-90, -35), "y": (-5, 20), "z": (-60, -25)},
         f"upperarm01.{back}": {"x": (15, 45), "y": (10, 38), "z": (-15, 15)},
         f"lowerarm01.{front}": {"hinge": (-40, 10)},
         f"lowerarm01.{back}": {"hinge": (-40, 10)},
         f"upperleg01.{back}": {"x": (-30, -5), "y": (-10, 5), "z": (-10, 10)},
         f"upperleg01.{front}": {"x": (0, 20), "y": (-10, 5), "z": (-10, 10)},
         f"lowerleg01.{back}": {"x": (0, 30), "z": (-3, 3)},
         f"lowerleg01.{front}": {"x": (0, 20), "z": (-3, 3)}}
    return o, {"front_arm": front}


def _family_reach(rng):
    """Both arms held straight out in front, near parallel (as in FAUST's pose 6): the
    abducted rest arm turned forward about the vertical (40-62 deg) and lifted (50-75 deg
    about x), which points it ahead at about shoulder height; elbows nearly straight."""
    o = {}
    for s in "LR":
        o[f"upperarm01.{s}"] = {"x": (-75, -50), "y": (-5, 10), "z": (-62, -40)}
        o[f"lowerarm01.{s}"] = {"hinge": (-40, -5)}
        o[f"clavicle.{s}"] = {"x": (-10, 5), "y": (-10, 5), "z": (-10, 10)}
    return o, {}


def _family_tree(rng):
    """Tree pose (as in FAUST's pose 7): standing on one leg, the other thigh lifted 20-60
    deg and turned out (abducted 25-45, rotated 20-40), the knee bent 110-140 so the foot
    comes to the standing leg; the arms raised (abducted 100-130 deg) with the elbows bent
    40-100, which brings the hands in front of the face."""
    s = "L" if rng.uniform() < 0.5 else "R"
    o = {f"upperleg01.{s}": {"x": (-60, -20), "y": (-45, -25), "z": (20, 40)},
         f"lowerleg01.{s}": {"x": (110, 140), "z": (-5, 5)}}
    for a in "LR":
        o[f"upperarm01.{a}"] = {"x": (-40, 0), "y": (-130, -100), "z": (-20, 20)}
        o[f"lowerarm01.{a}"] = {"hinge": (40, 100)}
        o[f"clavicle.{a}"] = {"x": (-10, 10), "y": (-30, -10), "z": (-10, 10)}
    return o, {"sides": [s]}


def _family_point(rng):
    """One arm raised forward and up above the shoulder (flexed 95-150 deg, turned ahead
    15-45, elbow nearly straight), the other hanging back (extended 0-40, brought in 10-38),
    as in FAUST's pose 8; legs near straight."""
    up = "L" if rng.uniform() < 0.5 else "R"
    down = "R" if up == "L" else "L"
    o = {f"upperarm01.{up}": {"x": (-150, -95), "y": (-20, 15), "z": (-45, -15)},
         f"lowerarm01.{up}": {"hinge": (-40, 20)},
         f"clavicle.{up}": {"x": (-10, 10), "y": (-25, -5), "z": (-10, 10)},
         f"upperarm01.{down}": {"x": (0, 40), "y": (10, 38), "z": (-15, 15)},
         f"lowerarm01.{down}": {"hinge": (-40, 20)}}
    for s in "LR":
        o[f"upperleg01.{s}"] = {"x": (-20, 10), "y": (-12, 5), "z": (-15, 15)}
        o[f"lowerleg01.{s}"] = {"x": (0, 20), "z": (-3, 3)}
    return o, {"raised_arm": up}


def _family_stride(rng):
    """A stride on a line, as FAUST's pose 8 stands: one leg ahead (hip flexed 10-35 deg),
    the other behind (extended 5-20), both thighs brought in 12-20 deg so the knees meet near
    the midline, knees a little bent; the arms swung or one raised forward as in ``swing``
    and ``point`` (half each), the arm opposite the forward leg ahead."""
    front = "L" if rng.uniform() < 0.5 else "R"
    back = "R" if front == "L" else "L"
    o = {f"upperleg01.{front}": {"x": (-35, -10), "y": (12, 20), "z": (-10, 10)},
         f"upperleg01.{back}": {"x": (5, 20), "y": (12, 20), "z": (-10, 10)},
         f"lowerleg01.{front}": {"x": (0, 25), "z": (-3, 3)},
         f"lowerleg01.{back}": {"x": (5, 30), "z": (-3, 3)}}
    raised = rng.uniform() < 0.5
    if raised:  # the arm opposite the forward leg raised forward above the shoulder
        o[f"upperarm01.{back}"] = {"x": (-150, -95), "y": (-20, 15), "z": (-45, -15)}
        o[f"clavicle.{back}"] = {"x": (-10, 10), "y": (-25, -5), "z": (-10, 10)}
    else:  # swung forward
        o[f"upperarm01.{back}"] = {"x": (-90, -35), "y": (-5, 20), "z": (-60, -25)}
    o[f"lowerarm01.{back}"] = {"hinge": (-40, 20)}
    o[f"upperarm01.{front}"] = {"x": (0, 40), "y": (10, 38), "z": (-15, 15)}
    o[f"lowerarm01.{front}"] = {"hinge": (-40, 20)}
    return o, {"front_leg": front, "arm": "raised" if raised else "swung"}


def _tree_overhead_pose(rng, hip: dict, knee: tuple):
    """A tree pose on one leg (drawn here) with the given hip and knee ranges, and both arms
    raised (abducted 122-130 deg), turned out 40-60 deg about the vertical so the elbows bend
    in the body's plane (45-70 deg), which brings the hands together over the head."""
    s = "L" if rng.uniform() < 0.5 else "R"
    o = {f"upperleg01.{s}": hip, f"lowerleg01.{s}": {"x": knee, "z": (-5, 5)}}
    for a in "LR":
        o[f"upperarm01.{a}"] = {"x": (-25, -5), "y": (-130, -122), "z": (40, 60)}
        o[f"lowerarm01.{a}"] = {"hinge": (45, 70)}
        o[f"clavicle.{a}"] = {"x": (-5, 5), "y": (-25, -15), "z": (-5, 5)}
    return o, {"sides": [s]}


def _family_tree_overhead(rng):
    """The tree pose with the hands joined above the head, as FAUST's pose 7 holds them: the
    legs as in ``tree``, the arms as :func:`_tree_overhead_pose` raises them."""
    return _tree_overhead_pose(rng, {"x": (-60, -20), "y": (-45, -25), "z": (20, 40)},
                               (110, 140))


def _family_tree_side(rng):
    """The tree pose as FAUST's pose 7 stands (hands as in ``tree_overhead``): the lifted
    thigh flexed 45-65 deg, abducted 30-40 and turned out 78-85 about the vertical, so the
    knee (bent 130-140) points out to the side and folds the shin across the body's plane
    until the foot reaches the midline by the standing knee, where ``tree`` lets the shin
    hang behind. The foot then touches the standing leg (0.2-0.5% of the faces intersect):
    prepare this family with ``--max-intersect 0.01``, or the collision check redraws it
    smaller, with the foot away from the knee."""
    return _tree_overhead_pose(rng, {"x": (-65, -45), "y": (-40, -30), "z": (78, 85)},
                               (130, 140))


def _family_free(rng):
    """Every joint uniform in :data:`FREE_RANGES` (generator version 2's distribution)."""
    return None, {}


#: pose families: name -> (default probability, sampler of the per-axis ranges it sets).
#: ``stand`` has probability 0 in the default mixture (generator version 3's draws are
#: unchanged); ``--families stand=1`` or a mixture such as ``stand=0.5,free=0.5`` uses it.
POSE_FAMILIES = {
    "free": (0.25, _family_free),
    "arms_raised": (0.17, _family_arms_raised),
    "arms_forward": (0.13, _family_arms_forward),
    "crouch": (0.10, _family_crouch),
    "kneel": (0.08, _family_kneel),
    "leg_lifted": (0.12, _family_leg_lifted),
    "torso": (0.15, _family_torso),
    "stand": (0.0, _family_stand),
    "swing": (0.0, _family_swing),
    "reach": (0.0, _family_reach),
    "tree": (0.0, _family_tree),
    "point": (0.0, _family_point),
    "stride": (0.0, _family_stride),
    "tree_overhead": (0.0, _family_tree_overhead),
    "tree_side": (0.0, _family_tree_side),
}


def default_mix() -> dict:
    """{family: probability} of the default mixture (families of probability 0 left out)."""
    return {n: p for n, (p, _) in POSE_FAMILIES.items() if p > 0}


def parse_mix(text: str) -> dict:
    """``"stand=0.5,free=0.5"`` -> {family: probability}, normalised to sum 1; raises
    ValueError naming an unknown family or a bad weight."""
    mix = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, sep, value = item.partition("=")
        if name not in POSE_FAMILIES:
            raise ValueError(f"--families: unknown family {name!r} "
                             f"(known: {', '.join(POSE_FAMILIES)})")
        try:
            w = float(value) if sep else float("nan")
        except ValueError:
            w = float("nan")
        if not (w >= 0 and np.isfinite(w)):
            raise ValueError(f"--families {item!r}: expected NAME=WEIGHT with WEIGHT >= 0")
        mix[name] = w
    total = sum(mix.values())
    if total <= 0:
        raise ValueError(f"--families {text!r}: the weights sum to 0")
    return {n: w / total for n, w in mix.items() if w > 0}


def sample_family(rng: np.random.Generator, mix: dict | None = None):
    """Draw a pose family: ``(name, ranges, info)``; ranges maps each joint to its per-axis
    ``(lo, hi)`` degrees (left-side convention, whole-chain ranges for spine and neck).
    ``mix``: {family: probability} (default :func:`default_mix`)."""
    names = list(POSE_FAMILIES)
    mix = default_mix() if mix is None else mix
    p = np.array([mix.get(n, 0.0) for n in names])
    name = names[int(rng.choice(len(names), p=p / p.sum()))]
    override, info = POSE_FAMILIES[name][1](rng)
    scale = 1.0 if override is None else JITTER
    ranges = {}
    for joint in JOINT_LIMITS:  # the family's axes; the free jitter on every other axis
        ranges[joint] = {k: (lo * scale, hi * scale)
                         for k, (lo, hi) in FREE_RANGES[_group(joint)].items()}
        if override is not None:
            ranges[joint].update(override.get(joint, {}))
    return name, ranges, info
