"""Synthetic humans from ``anny`` (Apache-2.0 parametric body model): canon's embedded default.

``python -m data_tools.prepare anny --out DIR --count N --seed S [--val-count V --test-count T]
[--cache-dir DIR] [--preview PNG]``

- **Bodies**: every phenotype parameter of anny (gender, age, muscle, weight, height,
  proportions) drawn uniformly in [0, 1], except age in [0.5, 1] (teenager to old adult;
  anny's age anchors are newborn -1/3, baby 0, child 1/3, young 2/3, old 1); ``--fix
  NAME=VALUE`` pins one.
- **Poses** (generator version 3): a mixture of pose families (:data:`POSE_FAMILIES`), each a
  distribution of per-axis angles of the major joints (spine, neck, head, clavicles,
  shoulders, elbows, wrists, hips, knees, ankles), inside anatomical limits
  (:data:`JOINT_LIMITS`: flexion / extension, ab- / adduction, twist, in degrees; shoulder
  flexion to 170 and abduction to ~178 from the body, hip flexion 120, knee flexion 140, hip
  twist -40 .. 85: the outward 85 only in ``tree_side``, the tree pose as FAUST's subjects
  hold it).
  ``free`` (25%) draws every joint uniformly in :data:`FREE_RANGES` (version 2's ranges);
  ``arms_raised`` (17%, one or both arms above the head), ``arms_forward`` (13%),
  ``crouch`` (10%, squat), ``kneel`` (8%, on both knees or on one), ``leg_lifted`` (12%, one
  thigh up) and ``torso`` (15%, turned 20-45 deg and bent forward or sideways) set the
  joints that make their pose, every other joint taking free jitter (:data:`FREE_RANGES`
  times :data:`JITTER`); left and right are drawn independently (a family picks its sides),
  so the pose breaks left-right symmetry. ``--pose-scale`` multiplies every angle (0: rest
  pose; above 1 clipped to the limits). Fingers, toes and face stay at rest. The family is in
  the shape's meta (``family``, ``family_info``). A sample whose self-intersection (anny's
  collision module: triangle pairs of different bones that cross) exceeds
  ``--max-intersect`` of the faces is redrawn in the same family with a smaller amplitude
  (x0.8 per try, up to 8 tries; the tries are recorded in the shape's meta).
- **Topology**: anny's ``anny-noeyes-notongue`` mesh: 13348 vertices, 26692 triangles, one
  closed connected component (genus 0). The default 13718-vertex mesh carries the eyeballs
  and the tongue as three separate components, which would make geodesics infinite and the
  Laplacian degenerate. Training shapes keep this topology; validation and test shapes are
  each remeshed independently (isotropic remeshing to about ``--remesh-vertices``, 5000 by
  default, :mod:`data_tools.remesh`) with the ground truth transferred by closest point, so no
  test connectivity is seen in training.
- **Frame and units**: metres; y up, facing +z, x left-right (FAUST's frame): anny's
  (x, y, z) -> (x, z, -y); feet on y = 0, centred in x and z.
- **Reference sampling**: every template vertex (s = 13348), so training targets are exact.
  A template-topology shape has ``corr = ref_map = arange``. A remeshed shape has ``corr[i]``
  = its vertex nearest to posed template vertex i, and ``ref_map[v]`` = the template vertex of
  largest barycentric weight at v's closest point on the posed template surface.
- **Symmetry** (method ``"template-reflection"``): the rest template reflected through its
  sagittal plane and matched vertex to vertex (:func:`data_tools.symmetry.template_reflection`);
  on anny an exact involution (largest mismatch 0.0 m), the same permutation for every posed
  shape. On a remeshed shape: the closest point of v on the posed template, carried through
  the template symmetry (same barycentrics on the mirrored triangle), gives v's counterpart
  on the surface; the vertices are then paired into an exact involution by greedy symmetric
  matching (:func:`data_tools.symmetry.make_involution`).

Every shape is seeded from ``(seed, index)`` (index running over train, then val, then
test), so the set is the same whatever ``--jobs``. anny's model is built once per process (a
module-level cache); its data is cached under ``--cache-dir`` (default
``~/.cache/canon/anny``, or ``$CANON_CACHE/anny``): the first build takes about a minute.
Throughput (measured on the 2-core dev machine while it was shared, load ~5): generator
version 3 takes 0.24 s per training shape in one process (pose, skinning, collision check;
4 of 100 shapes redrawn once by the collision check, none more), and ``--jobs 1 --count 100
--val-count 0 --test-count 0`` took 46 s end to end (model load included); version 2 was
measured at 0.11 s per shape at load ~8, and ``--jobs 2 --count 100`` at 63 s (16-shape
preview included), so 5000 training shapes take about 5-20 minutes with ``--jobs 2``. A remeshed val/test shape takes ~8 s (pymeshlab).
"""
from __future__ import annotations

import contextlib
import os
from functools import lru_cache, partial
from pathlib import Path

import numpy as np

from ..cache import input_key
from ..shape import Shape, mesh_area
from . import Plan, ShapeTask

HELP = "synthetic humans from the anny body model (no download; the embedded default)"
TOPOLOGY = "anny-noeyes-notongue"
PHENOTYPES = ("gender", "age", "muscle", "weight", "height", "proportions")
#: sampling range of each phenotype (anny's parameters are all in [0, 1])
PHENOTYPE_RANGES = {"gender": (0.0, 1.0), "age": (0.5, 1.0), "muscle": (0.0, 1.0),
                    "weight": (0.0, 1.0), "height": (0.0, 1.0), "proportions": (0.0, 1.0)}
#: bump when the generator changes what it makes (part of every shape's input key)
GENERATOR_VERSION = 3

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
#: anny (x right-left, y back-front, z up) -> canon's frame (x, y up, z front)
TO_CANON = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
MAX_TRIES = 8


def add_arguments(parser) -> None:
    """Options of the anny source."""
    parser.add_argument("--count", type=int, default=200, help="training shapes (paper: 5000)")
    parser.add_argument("--val-count", type=int, default=8,
                        help="validation shapes, remeshed (paper: 500)")
    parser.add_argument("--test-count", type=int, default=8, help="test shapes, remeshed")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pose-scale", type=float, default=1.0,
                        help="multiplier on every joint range (0: rest pose)")
    parser.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                        help=f"pin a phenotype ({', '.join(PHENOTYPES)}) to a value in [0, 1]")
    parser.add_argument("--families", default=None, metavar="NAME=W,...",
                        help="pose-family mixture, e.g. stand=1 or stand=0.5,free=0.5 "
                             f"(families: {', '.join(POSE_FAMILIES)}; default: every "
                             "family but stand, at generator version 3's weights)")
    parser.add_argument("--max-intersect", type=float, default=0.002,
                        help="largest fraction of self-intersecting faces accepted")
    parser.add_argument("--remesh-vertices", type=int, default=5000,
                        help="about this many vertices for remeshed val/test shapes")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help="anny's model cache (default ~/.cache/canon/anny)")
    parser.add_argument("--preview", type=Path, default=None, metavar="PNG",
                        help="write a contact sheet of the first 16 training shapes")


def _parse_fix(items) -> dict:
    fixed = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--fix {item!r}: expected NAME=VALUE")
        if name not in PHENOTYPES:
            raise ValueError(f"--fix {item!r}: unknown phenotype {name!r}; phenotypes are "
                             f"{', '.join(PHENOTYPES)}")
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"--fix {item!r}: {value!r} is not a number") from None
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"--fix {item!r}: value must be in [0, 1]")
        fixed[name] = v
    return fixed


# ----------------------------------------------------------------------------- the model

@contextlib.contextmanager
def _stderr_silenced():
    """Silence file descriptor 2 (C-level prints such as warp's "no CUDA driver" banner)."""
    import sys

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real fd 2 (e.g. captured): nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _init_warp(cache_dir: str) -> None:
    """Initialise NVIDIA warp quietly, its kernel cache inside ``cache_dir``."""
    import warp

    if getattr(warp, "_canon_initialised", False):
        return
    warp.config.log_level = getattr(warp, "LOG_WARNING", 30)
    warp.config.quiet = True
    if warp.config.kernel_cache_dir is None and "WARP_CACHE_PATH" not in os.environ:
        warp.config.kernel_cache_dir = str(Path(cache_dir) / "warp")
    with _stderr_silenced():
        warp.init()
    warp._canon_initialised = True


def _prune_cache(cache_dir: str) -> None:
    """Drop anny's intermediate cache files once the compact model data is cached (they
    take ~770 MB; only ``build_compact_model_data_*`` is read back)."""
    for vdir in Path(cache_dir).glob("v*"):
        if any(vdir.glob("build_compact_model_data_*.safetensors")):
            for pattern in ("load_data_*.safetensors", "build_model_data_*.safetensors"):
                for f in vdir.glob(pattern):
                    with contextlib.suppress(OSError):
                        f.unlink()


@lru_cache(maxsize=2)
def body_model(cache_dir: str):
    """anny's model (built once per process; its data cached in ``cache_dir``)."""
    try:
        Path(cache_dir).mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"--cache-dir {cache_dir}: cannot create it ({e})") from e
    if not os.access(cache_dir, os.W_OK):
        raise ValueError(f"--cache-dir {cache_dir}: not writable")
    _init_warp(cache_dir)
    import anny
    import anny.paths

    anny.paths.set_anny_cache_path(cache_dir)
    with _stderr_silenced():
        model = anny.Anny(topology=TOPOLOGY)
    _prune_cache(cache_dir)
    missing = [j for j in JOINT_LIMITS if j not in model.bone_labels]
    if missing:
        raise RuntimeError(f"anny {anny.__version__}: joints {missing} not in its rig")
    return model


@lru_cache(maxsize=2)
def template(cache_dir: str):
    """Rest template in canon's frame: V (n, 3) float64, F (m, 3) int64, sym (n,) int64, and
    the largest reflection mismatch (metres)."""
    from ..symmetry import template_reflection

    model = body_model(cache_dir)
    V = model.template_vertices.detach().cpu().numpy().astype(np.float64) @ TO_CANON.T
    F = model.faces.detach().cpu().numpy().astype(np.int64)
    sym, mismatch = template_reflection(V, axis=0, center=0.0)
    return V, F, sym, mismatch


@lru_cache(maxsize=2)
def _collisions(cache_dir: str):
    body_model(cache_dir)
    with _stderr_silenced():
        from anny.utils.collision import SelfInterpenetrationModule

        return SelfInterpenetrationModule(body_model(cache_dir))


@lru_cache(maxsize=2)
def _elbow_axes(cache_dir: str) -> dict:
    """Rest hinge axis (upper arm x forearm, anny frame) of each elbow, unit vectors."""
    model = body_model(cache_dir)
    import torch

    with torch.no_grad():
        H = model()["bone_poses"][0, :, :3, 3].cpu().numpy().astype(np.float64)
    lab = model.bone_labels
    axes = {}
    for side in ("L", "R"):
        s, e, w = (lab.index(f"{b}.{side}") for b in ("upperarm01", "lowerarm01", "wrist"))
        a = np.cross(H[e] - H[s], H[w] - H[e])
        axes[f"lowerarm01.{side}"] = a / np.linalg.norm(a)
    return axes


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


def random_pose(rng: np.random.Generator, amplitude: float, cache_dir: str,
                ranges: dict | None = None) -> dict:
    """A random pose: {joint: (3,) rotation vector in radians (anny's local-ref axes)}.

    Each axis angle is uniform in its range (``ranges``, from :func:`sample_family`; a family
    is drawn from ``rng`` when None) times ``amplitude``, clipped to :data:`JOINT_LIMITS`;
    chain joints (spine, neck) take an
    even share; right-side joints mirror the left ranges ((x, y, z) -> (x, -y, -z)).
    """
    if ranges is None:
        ranges = sample_family(rng)[1]
    hinge_axes = _elbow_axes(cache_dir)
    pose = {}
    for joint, lim in JOINT_LIMITS.items():
        share = 1.0 / lim.get("chain", 1)
        r = ranges[joint]
        rv = np.zeros(3)
        for k, axis in (("x", 0), ("y", 1), ("z", 2)):
            if k in r:
                a = np.clip(rng.uniform(*r[k]) * amplitude, *lim[k])  # --pose-scale > 1
                rv[axis] = np.deg2rad(a) * share
        if "hinge" in r:
            a = np.clip(rng.uniform(*r["hinge"]) * amplitude, *lim["hinge"])
            rv = rv + np.deg2rad(a) * hinge_axes[joint]
        elif joint.endswith(".R"):
            rv = rv * [1.0, -1.0, -1.0]
        pose[joint] = rv
    return pose


def joint_angles(pose: dict, cache_dir: str) -> dict:
    """Inverse of :func:`random_pose`'s parametrisation: {joint: {axis: whole-chain degrees,
    left-side convention}}, comparable with :data:`JOINT_LIMITS`."""
    hinge_axes = _elbow_axes(cache_dir)
    out = {}
    for joint, rv in pose.items():
        lim = JOINT_LIMITS[joint]
        rv = np.rad2deg(np.asarray(rv, float)) * lim.get("chain", 1)
        if "hinge" in lim:
            out[joint] = {"hinge": float(rv @ hinge_axes[joint])}
            continue
        if joint.endswith(".R"):
            rv = rv * [1.0, -1.0, -1.0]
        out[joint] = {k: float(rv[i]) for i, k in enumerate("xyz") if k in lim}
    return out


def _pose_tensors(pose: dict):
    import torch
    from scipy.spatial.transform import Rotation

    out = {}
    for joint, rv in pose.items():
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
        out[joint] = torch.from_numpy(T[None])
    return out


def draw(index: int, seed: int, fixed: dict, mix: dict | None = None):
    """The random draws of shape ``index`` before its pose angles: ``(rng, phenotype,
    (family, ranges, info))``; ``rng`` then draws the angles (and any redraws). ``mix``: the
    pose-family mixture (default :func:`default_mix`)."""
    rng = np.random.default_rng([seed, index])
    pheno = {k: fixed.get(k, float(rng.uniform(*PHENOTYPE_RANGES[k]))) for k in PHENOTYPES}
    return rng, pheno, sample_family(rng, mix)


def posed_body(index: int, seed: int, pose_scale: float, fixed: dict, max_intersect: float,
               cache_dir: str, mix: dict | None = None):
    """Shape ``index``: vertices (n, 3) float64 in canon's frame (metres), and a meta dict
    (phenotype, pose family and its sides, pose, self-intersecting fraction of faces, tries,
    final amplitude). ``mix``: the pose-family mixture (default :func:`default_mix`)."""
    import torch

    model = body_model(cache_dir)
    collide = _collisions(cache_dir)
    rng, pheno, (family, ranges, info) = draw(index, seed, fixed, mix)
    coeffs = torch.tensor([[pheno[k] for k in model.phenotype_labels]], dtype=torch.float64)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny problems: threads only contend (and prepare has --jobs)
    try:
        with torch.no_grad():
            amplitude = pose_scale
            for attempt in range(1, MAX_TRIES + 1):
                pose = random_pose(rng, amplitude, cache_dir, ranges)
                out = model(pose_parameters=_pose_tensors(pose), phenotype_kwargs=coeffs)
                verts = out["vertices"][0]
                hit = collide.detect_self_intersections(verts)
                frac = float((hit >= 0).float().mean())
                if frac <= max_intersect or attempt == MAX_TRIES:
                    break
                amplitude *= 0.8  # redraw, same family, smaller angles
            V = verts.detach().cpu().numpy().astype(np.float64)
    finally:
        torch.set_num_threads(threads)
    V = V @ TO_CANON.T
    V -= [V[:, 0].mean(), V[:, 1].min(), V[:, 2].mean()]  # feet on y = 0, centred in x, z
    meta = {"phenotype": pheno, "family": family, "family_info": info,
            "intersecting_faces": frac, "tries": attempt,
            "amplitude": amplitude, "pose_deg": {j: np.rad2deg(r).round(2).tolist()
                                                 for j, r in pose.items()}}
    return V, meta


def transfer_to_remeshed(V: np.ndarray, F: np.ndarray, sym_t: np.ndarray, R: np.ndarray):
    """Ground truth of a remeshing R (k, 3) of the posed template (V, F), by closest point.

    Returns ``(corr (n,), ref_map (k,), sym (k,))``, int64: ``corr[i]`` the vertex of R
    nearest to template vertex i; ``ref_map[v]`` the template vertex of largest barycentric
    weight at v's closest point on (V, F); ``sym`` an involution on R's vertices pairing each
    v with the vertex nearest to the mirror (through the template symmetry ``sym_t``) of its
    closest point.
    """
    from scipy.spatial import cKDTree

    from ..remesh import closest_points
    from ..symmetry import make_involution

    corr = cKDTree(R).query(V)[1].astype(np.int64)
    face, bary, _ = closest_points(V, F, R)
    tri = F[face]
    ref_map = tri[np.arange(len(R)), np.argmax(bary, 1)].astype(np.int64)
    mirror = (bary[:, :, None] * V[sym_t[tri]]).sum(1)  # counterpart of each v on the surface
    sym = make_involution(mirror, R, k=8, method="greedy")
    return corr, ref_map, sym


def build_shape(index: int, name: str, split: str, seed: int, pose_scale: float,
                fixed: tuple, max_intersect: float, remesh_vertices: int,
                cache_dir: str, mix: tuple | None = None) -> Shape:
    """One synthetic human; remeshed (and its correspondence transferred) unless ``train``."""
    from ..remesh import isotropic_remesh

    _, F, sym_t, _ = template(cache_dir)
    V, meta = posed_body(index, seed, pose_scale, dict(fixed), max_intersect, cache_dir,
                         None if mix is None else dict(mix))
    n = len(V)
    if split == "train":
        ids = np.arange(n, dtype=np.int64)
        return Shape(name=name, points=V.astype(np.float32), faces=F, corr=ids, ref_map=ids,
                     sym=sym_t.copy(), area=mesh_area(V, F), cls="", meta=meta)
    R, G = isotropic_remesh(V, F, remesh_vertices)
    corr, ref_map, sym = transfer_to_remeshed(V, F, sym_t, R)
    return Shape(name=name, points=R.astype(np.float32), faces=G, corr=corr, ref_map=ref_map,
                 sym=sym, area=mesh_area(R, G), cls="", meta=meta)


def default_cache_dir() -> Path:
    """``~/.cache/canon/anny`` (or ``$CANON_CACHE/anny``)."""
    root = os.environ.get("CANON_CACHE", str(Path.home() / ".cache" / "canon"))
    return Path(root) / "anny"


def plan(args) -> Plan:
    """Plan the anny source: ``count`` train, ``val_count`` val and ``test_count`` test shapes."""
    if args.count <= 0:
        raise ValueError(f"--count must be positive, got {args.count}")
    if args.val_count < 0 or args.test_count < 0:
        raise ValueError("--val-count and --test-count must be >= 0")
    if args.remesh_vertices < 100:
        raise ValueError(f"--remesh-vertices {args.remesh_vertices}: too few (>= 100)")
    if not 0.0 <= args.pose_scale <= 2.0:
        raise ValueError(f"--pose-scale {args.pose_scale}: must be in [0, 2]")
    if not 0.0 <= args.max_intersect <= 1.0:
        raise ValueError(f"--max-intersect {args.max_intersect}: must be in [0, 1]")
    fixed = _parse_fix(args.fix)
    mix = None if getattr(args, "families", None) is None else parse_mix(args.families)
    cache_dir = str(Path(args.cache_dir or default_cache_dir()).expanduser().resolve())
    _, F, _, mismatch = template(cache_dir)
    import anny

    params = {"anny_version": anny.__version__, "generator_version": GENERATOR_VERSION,
              "topology": TOPOLOGY, "template_vertices": int(F.max() + 1),
              "count": args.count, "val_count": args.val_count, "test_count": args.test_count,
              "seed": args.seed, "pose_scale": args.pose_scale, "fixed": fixed,
              "phenotype_ranges": PHENOTYPE_RANGES, "joint_limits_deg": JOINT_LIMITS,
              "pose_families": default_mix() if mix is None else mix,
              "free_ranges_deg": FREE_RANGES, "jitter": JITTER,
              "max_intersect": args.max_intersect, "remesh_vertices": args.remesh_vertices,
              "reference_sampling": "every template vertex",
              "units": "metres", "frame": "y up, facing +z, x left-right"}
    key_params = {k: v for k, v in params.items()
                  if k not in ("count", "val_count", "test_count")}
    tasks, splits, index = [], {}, 0
    for split, count in (("train", args.count), ("val", args.val_count),
                         ("test", args.test_count)):
        splits[split] = []
        for _ in range(count):
            name = f"anny_{index:05d}"
            key = input_key("anny", index, split, key_params)
            tasks.append(ShapeTask(name=name, split=split, key=key, build=partial(
                build_shape, index, name, split, args.seed, args.pose_scale,
                tuple(sorted(fixed.items())), args.max_intersect, args.remesh_vertices,
                cache_dir, None if mix is None else tuple(sorted(mix.items())))))
            splits[split].append(name)
            index += 1
    if args.preview is not None:
        from ..preview import contact_sheet

        shapes = [t.build() for t in tasks[:16]]
        contact_sheet([(s.points, s.faces, f"{s.name} {s.meta['family']}") for s in shapes],
                      args.preview,
                      title=f"anny synthetic humans (seed {args.seed})")
    return Plan(tasks=tasks, splits=splits, pairing="all", params=params,
                frame={"up": "y", "facing": "+z", "units": "metres"},
                symmetry={"method": "template-reflection",
                          "plane": "x = 0 of the rest template (anny's sagittal plane)",
                          "max_mismatch_m": mismatch,
                          "remeshed": "closest point on the posed template, mirrored through "
                                      "the template symmetry, paired into an involution"},
                eval_splits=("val", "test"))
