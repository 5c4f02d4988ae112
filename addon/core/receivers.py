"""Shading points for the vertex target, and the map back to mesh corners.

One receiver per distinct (vertex, corner normal, albedo) of a mesh: hard edges stay hard
(corners with different normals get their own receivers) and smooth meshes pay once per vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Receivers, _as


@dataclass(frozen=True)
class VertexReceivers:
    """Receivers of one mesh plus the corner map.

    - `receivers`: `Receivers`, (R,) in receiver order.
    - `corner_receiver`: int32 (C,), receiver that gives the value of each mesh corner (loop).
    """

    receivers: Receivers
    corner_receiver: np.ndarray


def vertex_receivers(vertex_position, corner_vertex, corner_normal, corner_albedo,
                     corner_face_center=None, normal_tolerance: float = 1e-4) -> VertexReceivers:
    """Deduplicate mesh corners into receivers.

    `vertex_position`: float (V, 3) world positions; `corner_vertex`: int (C,) vertex of each
    corner; `corner_normal`: float (C, 3) world unit normals; `corner_albedo`: float (C, 3);
    `corner_face_center`: optional float (C, 3), center of each corner's face; the receivers'
    `inset` points from the vertex toward the mean of those centers. Corners whose normals
    round to the same multiples of `normal_tolerance` (per component) share a receiver.
    """
    vp = _as("vertex_position", vertex_position, np.float32, (-1, 3))
    cv = _as("corner_vertex", corner_vertex, np.int64, (-1,))
    cn = _as("corner_normal", corner_normal, np.float32, (cv.shape[0], 3))
    ca = _as("corner_albedo", corner_albedo, np.float32, (cv.shape[0], 3))
    if cv.size and (cv.min() < 0 or cv.max() >= vp.shape[0]):
        raise ValueError("corner_vertex: index outside vertex_position")
    if not cv.size:
        empty = Receivers(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
        return VertexReceivers(empty, np.zeros(0, np.int32))
    qn = np.round(cn / normal_tolerance).astype(np.int64)
    qa = np.round(ca * 4096).astype(np.int64)
    key = np.column_stack([cv, qn, qa])
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # Average the normals of the corners that merged, so the result does not depend on order.
    normal = np.zeros((first.shape[0], 3), np.float64)
    np.add.at(normal, inverse, cn.astype(np.float64))
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(length > 0, normal / np.maximum(length, 1e-30), cn[first])
    inset = None
    if corner_face_center is not None:
        fc = _as("corner_face_center", corner_face_center, np.float64, (cv.shape[0], 3))
        toward = np.zeros((first.shape[0], 3), np.float64)
        np.add.at(toward, inverse, fc - vp[cv].astype(np.float64))
        inset = toward / np.bincount(inverse, minlength=first.shape[0])[:, None]
    rec = Receivers(position=vp[cv[first]], normal=normal, albedo=ca[first], inset=inset)
    return VertexReceivers(rec, inverse.astype(np.int32))


def point_domain_mean(corner_values, corner_vertex, vertex_count: int) -> np.ndarray:
    """Mean of the corner values at each vertex (Cycles' POINT domain). float32 (V, K)."""
    values = np.asarray(corner_values, np.float64)
    cv = np.asarray(corner_vertex, np.int64)
    total = np.zeros((vertex_count,) + values.shape[1:], np.float64)
    np.add.at(total, cv, values)
    count = np.bincount(cv, minlength=vertex_count).astype(np.float64)
    shape = (-1,) + (1,) * (values.ndim - 1)
    return (total / np.maximum(count, 1).reshape(shape)).astype(np.float32)
