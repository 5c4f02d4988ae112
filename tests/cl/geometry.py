"""Triangle scenes with known answers, built in numpy (no bpy) for engine tests."""

from __future__ import annotations

import numpy as np

from addon.core.scene import Lights, Receivers, SceneArrays


def quad(center, half_u, half_v, n: int = 8) -> np.ndarray:
    """An n x n grid of triangles spanning center +- half_u +- half_v; normal = u x v."""
    c, hu, hv = (np.asarray(a, np.float64) for a in (center, half_u, half_v))
    g = np.linspace(-1, 1, n + 1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)

    def p(a, b):
        return c + a[:, None] * hu + b[:, None] * hv

    a, b, cc, d = p(g[i], g[j]), p(g[i + 1], g[j]), p(g[i + 1], g[j + 1]), p(g[i], g[j + 1])
    return np.concatenate([np.stack([a, b, cc], 1), np.stack([a, cc, d], 1)])


def disk(center_z: float, radius: float, facing_up: bool, rings: int = 16,
         segments: int = 96) -> np.ndarray:
    """A disk of triangles in the plane z = center_z, normal +z or -z."""
    tris = []
    for k in range(rings):
        r0, r1 = radius * k / rings, radius * (k + 1) / rings
        t = 2 * np.pi * np.arange(segments + 1) / segments
        p = lambda r, a: np.stack([r * np.cos(a), r * np.sin(a), np.full_like(a, center_z)], 1)  # noqa: E731
        a, b, c, d = p(r0, t[:-1]), p(r1, t[:-1]), p(r1, t[1:]), p(r0, t[1:])
        tris.append(np.stack([a, b, c], 1))
        if k:
            tris.append(np.stack([a, c, d], 1))
    tv = np.concatenate(tris)
    return tv if facing_up else tv[:, ::-1]


def inward_box(half: float = 1.0, n: int = 8) -> np.ndarray:
    """Closed cube [-half, half]^3 with normals pointing inside."""
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            e = np.eye(3)
            u, v = e[(axis + 1) % 3] * half, e[(axis + 2) % 3] * half
            # u x v = +axis; inward normal at +half is -axis: swap for sign > 0.
            faces.append(quad(e[axis] * sign * half, v if sign > 0 else u,
                              u if sign > 0 else v, n))
    return np.concatenate(faces)


def outward_box(lo, hi, n: int = 8) -> np.ndarray:
    """Closed box [lo, hi] (a slab, a table top) with normals pointing outside."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    return (inward_box(1.0, n)[:, ::-1] + 1.0) * 0.5 * (hi - lo) + lo


def uv_sphere(radius: float, rings: int = 24, segments: int = 48) -> np.ndarray:
    """A sphere of triangles about the origin (normals outward, corners on the sphere)."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)

    def p(i, j):
        return radius * np.stack([np.sin(theta[i]) * np.cos(phi[j]),
                                  np.sin(theta[i]) * np.sin(phi[j]), np.cos(theta[i])], -1)

    i, j = np.meshgrid(np.arange(rings), np.arange(segments), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b, c, d = p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def flat_normals(tv: np.ndarray) -> np.ndarray:
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    return np.repeat(n[:, None], 3, axis=1)


def centroid_receivers(scene: SceneArrays, albedo: float = 0.5) -> Receivers:
    """One receiver per triangle: its centroid and face normal, a grey albedo."""
    tv = scene.triangle_vertices
    return Receivers(tv.mean(axis=1), flat_normals(tv)[:, 0],
                     np.full((len(tv), 3), albedo))


def make_scene(parts: list[tuple[np.ndarray, tuple, tuple]], lights: Lights | None = None,
               world=(0, 0, 0)) -> SceneArrays:
    """SceneArrays from (triangles, albedo, emission) parts, one material per part."""
    tv = np.concatenate([p[0] for p in parts])
    mat = np.concatenate([np.full(len(p[0]), k, np.int32) for k, p in enumerate(parts)])
    keep = np.linalg.norm(np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]), axis=1) > 0
    tv, mat = tv[keep], mat[keep]
    return SceneArrays(
        triangle_vertices=tv, triangle_normals=flat_normals(tv), triangle_material=mat,
        material_albedo=[p[1] for p in parts], material_emission=[p[2] for p in parts],
        lights=lights if lights is not None else Lights.empty(), world_color=world,
        triangle_object=mat, object_names=tuple(f"part{k}" for k in range(len(parts))))
