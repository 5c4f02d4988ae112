"""Vertex receivers split where some of their faces touch another object (contact).

How it works
------------
A vertex receiver stands for every corner around its vertex that shares its normal: a vertex of
a flat floor grid stands for the four quads around it (receivers.py). Where an object stands
on the floor with a corner on that vertex (a table leg on a grid snapped floor, a wall standing
on a slab), one of those quads lies under the object and the others in the open. Cycles bakes
each corner a little inside its own face, so the corner under the leg is dark and the other
three are lit; one shared receiver gives all four one value, dark or lit by where the vertex
rounds to (on the suite's interior, four such vertices under table legs gave the AO bake 1.86%
relative RMSE instead of 1.24%).

So each corner of a receiver with corners on more than one face gets a test point a little
toward its own face's center (the bake's `CONTACT_STEP_RADII`: Cycles evaluates a corner at its
vertex, so only an object whose boundary passes through the vertex matters). A first pass of
NEAR_SAMPLES short rays finds the receivers with anything near a corner; for those only, cosine
rays (`back_face_fraction` with `near`) count as blocked when they meet the back of a surface or
any surface closer than `reach`, and a point blocked on CONTACT_FRACTION of them or more is in
contact. Where a receiver has corners in contact and corners in the open, the corners in
contact share a receiver of their own and each open corner gets one too (`regroup`: same point
and normal, inset toward its own faces): at a house's corner one ground quad runs along the
sunlit wall and the next along the shaded one, and Cycles gives them 0.21 and 0.04. The bake
then treats them as any receiver (the one under the leg is enclosed, the others see the
room). Receivers whose corners agree are left as they are, so the split costs rays and
nothing else where nothing touches.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .bvh import TriangleBVH
from .cl_runtime import Runtime
from .direct import back_face_fraction
from .receivers import ReceiverCorners, inset_points, lift_above_faces
from .scene import Receivers, SceneArrays

NEAR_SAMPLES = 4
NEAR_REACH = 5.0
"""First pass, at every corner that may disagree: NEAR_SAMPLES rays of NEAR_REACH times the
second pass's reach. A receiver none of whose corners' rays meets anything has nothing
touching its vertex and is left alone; the second pass tests only the others (on the suite's
interior about 3% of them), so the split costs short rays where nothing touches."""
CONTACT_SAMPLES = 8
"""Second pass: rays per test point. The two classes differ by far more than their sampling
noise (under a leg every ray is blocked, beside it a few of the low ones)."""
CONTACT_FRACTION = 0.5
"""Share of blocked rays from which a corner's point counts as in contact."""
CONTACT_MAX_OPEN = int(np.floor(CONTACT_SAMPLES * (1.0 - CONTACT_FRACTION))) + 1
"""Open rays after which a point is certainly below CONTACT_FRACTION (it stops tracing)."""


@dataclass(frozen=True)
class ContactSplit:
    """Receivers after the split at contact.

    - `receivers`: `Receivers` (R + K,): the R given ones (insets of split ones changed), then
      the K added by the split.
    - `corner_receiver`: int32 (C,), the receiver of each corner among those R + K.
    - `split`: int (K,), the given receiver each added one was split from.
    """

    receivers: Receivers
    corner_receiver: np.ndarray
    split: np.ndarray


def corner_points(receivers: Receivers, corners: ReceiverCorners, max_step: float
                  ) -> np.ndarray:
    """Each corner's receiver moved toward the corner's own face center, as far as
    `inset_receivers` would move a receiver with that inset. float32 (C, 3)."""
    return inset_points(receivers.position[corners.corner_receiver], corners.corner_inset,
                        max_step)


def candidate_corners(corners: ReceiverCorners, receiver_count: int) -> np.ndarray:
    """bool (C,): corners of receivers that stand for more than one face (corners whose insets
    differ); only those can disagree."""
    cr = corners.corner_receiver.astype(np.int64)
    direction = corners.corner_inset.astype(np.float64)
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-30)
    first = corners.first_corners(receiver_count)
    apart = np.einsum("ij,ij->i", direction, direction[first[cr]]) < 1.0 - 1e-6
    several = np.zeros(receiver_count, bool)
    several[cr[apart]] = True
    return several[cr]


def split_at_contact(rt: Runtime, scene: SceneArrays, receivers: Receivers,
                     corners: ReceiverCorners, *, max_step: float, reach: float,
                     bvh: TriangleBVH | None = None,
                     cancel: Callable[[], bool] | None = None) -> ContactSplit:
    """Split the receivers whose corners are partly in contact (see the module docstring).
    `max_step`: how far at most a corner's test point lies from its vertex; `reach`: distance
    within which any surface blocks a test ray."""
    if corners.count and (corners.corner_receiver.min() < 0
                          or corners.corner_receiver.max() >= receivers.count):
        raise ValueError("corners: corner_receiver outside the receivers")
    unchanged = ContactSplit(receivers, corners.corner_receiver, np.zeros(0, np.int64))
    test = np.flatnonzero(candidate_corners(corners, receivers.count))
    if test.size == 0:
        return unchanged
    cr = corners.corner_receiver.astype(np.int64)
    points = corner_points(receivers, corners, max_step)
    normals = receivers.normal[cr]
    # First pass: does anything lie near any corner of the receiver?
    near = back_face_fraction(rt, scene, points[test], normals[test], bvh=bvh,
                              samples=NEAR_SAMPLES, max_open=NEAR_SAMPLES + 1,
                              near=NEAR_REACH * reach, far=NEAR_REACH * reach, cancel=cancel)
    touched = np.zeros(receivers.count, bool)
    touched[cr[test[near > 0]]] = True
    test = test[touched[cr[test]]]
    if test.size == 0:
        return unchanged
    # Second pass, every corner of those receivers: in contact, or open?
    blocked_share = back_face_fraction(rt, scene, points[test], normals[test], bvh=bvh,
                                       samples=CONTACT_SAMPLES, max_open=CONTACT_MAX_OPEN,
                                       near=reach, cancel=cancel)
    in_contact = np.zeros(corners.count, bool)
    in_contact[test] = blocked_share >= CONTACT_FRACTION
    # Where some corners of a receiver touch and some do not, the touching ones share one
    # receiver and each open one gets its own: they border different surfaces (at a house's
    # corner one ground quad runs along the sunlit wall, the next along the shaded one).
    touching = np.bincount(cr, weights=in_contact, minlength=receivers.count)
    total = np.bincount(cr, minlength=receivers.count)
    mixed = (touching > 0) & (touching < total)
    label = np.where(mixed[cr], np.where(in_contact, corners.count, np.arange(corners.count)),
                     0)
    return regroup(receivers, corners, label)


def regroup(receivers: Receivers, corners: ReceiverCorners, label: np.ndarray) -> ContactSplit:
    """Receivers split by `label` (int (C,)): the corners of a receiver with equal labels
    share one receiver, inset toward the mean of their own faces' centers (lifted above those
    faces); the group of a receiver's lowest label keeps the receiver's index, the others are
    appended."""
    cr = corners.corner_receiver.astype(np.int64)
    label = np.asarray(label, np.int64)
    keys, group = np.unique(np.column_stack([cr, label]), axis=0, return_inverse=True)
    group = group.reshape(-1)
    keeps = np.ones(keys.shape[0], bool)
    keeps[1:] = keys[1:, 0] != keys[:-1, 0]
    if keeps.all():
        return ContactSplit(receivers, corners.corner_receiver, np.zeros(0, np.int64))
    group_receiver = keys[:, 0].copy()
    group_receiver[~keeps] = receivers.count + np.arange(int((~keeps).sum()))
    corner_receiver = group_receiver[group]
    split = keys[~keeps, 0]
    count = receivers.count + split.size
    sources = np.concatenate([np.arange(receivers.count), split])
    # Every receiver that was split, in all its groups, gets the inset of its own corners.
    was_split = np.zeros(receivers.count, bool)
    was_split[split] = True
    changed = np.flatnonzero(was_split[sources])
    regrouped = was_split[cr]
    toward = np.zeros((count, 3), np.float64)
    np.add.at(toward, corner_receiver[regrouped],
              corners.corner_inset[regrouped].astype(np.float64))
    members = np.maximum(np.bincount(corner_receiver[regrouped], minlength=count), 1)
    toward /= members[:, None]
    normal = receivers.normal[sources]
    face_normal = np.zeros((corners.count, 3))
    face_normal[regrouped] = corners.corner_face_normal[regrouped]
    lifted = lift_above_faces(toward, normal, face_normal, corner_receiver)
    inset = receivers.inset[sources].astype(np.float64)
    inset[changed] = lifted[changed]
    out = Receivers(position=receivers.position[sources], normal=normal,
                    albedo=receivers.albedo[sources], inset=inset,
                    geometric_normal=receivers.geometric_normal[sources])
    return ContactSplit(out, corner_receiver.astype(np.int32), split)
