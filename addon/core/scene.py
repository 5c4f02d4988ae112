"""Arrays that describe a scene to the engine: geometry, materials, lights, world.

These are the only inputs of the bake besides the receivers. They are produced by
`addon.blender.extract` from Blender's evaluated depsgraph (or by tests and `.npz` files),
in world space, with modifiers and instances applied. Nothing here imports bpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .settings import FLOAT32_SLACK
from .textures import AlbedoMaps
from .validate import as_array, check_finite

# Light types, shared with kernels/records.h (PBGI_LIGHT_*).
LIGHT_POINT = 0
LIGHT_SPOT = 1
LIGHT_SUN = 2
LIGHT_AREA_RECT = 3
LIGHT_AREA_DISK = 4
LIGHT_TRIANGLE = 5  # an emissive triangle as a light (emitters.py): two-sided, like Cycles'

MAX_EMISSION = 1e20
"""Largest emitted radiance the engine takes: its float32 sums (radiance times area, SH power
of clusters) overflow a little above it, and an emitter of 1e22 baked 0 (issue 14)."""


def above_max_emission(values) -> bool:
    """Whether any of `values` exceeds MAX_EMISSION by more than float32 rounding (a strength
    of exactly 1e20 is stored as 1.00000002e20)."""
    return bool(np.any(np.asarray(values) > MAX_EMISSION * (1.0 + FLOAT32_SLACK)))

LIGHT_ARRAYS = ("kind", "position", "direction", "axis_u", "axis_v", "power", "radius",
                "spot_cos_half", "spot_smooth", "sun_half_angle", "soft_falloff")


_as = as_array  # short local names for the many checks below
_finite = check_finite


@dataclass(frozen=True)
class Lights:
    """Analytic lamps, one row per light, world space, Blender units.

    - `kind`: int32 (L,), LIGHT_* constant.
    - `position`: float32 (L, 3), light origin (area light center).
    - `direction`: float32 (L, 3), unit vector the light points along (spot axis, sun travel
      direction, area light emitting side); the light object's local -Z.
    - `axis_u`, `axis_v`: float32 (L, 3), area lights: half-extent vectors of the rectangle
      (or the ellipse's semi-axes) in world space, object scale included; triangles: the
      edges from corner `position` to the other two; zero otherwise.
    - `power`: float32 (L, 3), RGB: watts for point/spot/area (color * energy), W/m^2 for sun.
    - `radius`: float32 (L,), point/spot sphere radius (soft shadows); 0 = hard.
    - `spot_cos_half`: float32 (L,), cos(spot_size / 2); spot lights only.
    - `spot_smooth`: float32 (L,), (1 - spot_cos_half) * spot_blend; spot lights only.
    - `sun_half_angle`: float32 (L,), half of the sun's angular diameter, radians.
    - `soft_falloff`: bool (L,), point/spot: Blender's "Soft Falloff" (the sphere acts as a disk
      facing the point; Blender's default) rather than a true sphere. None = all True.
    - `name`: tuple of str, the light object's name, for messages.
    """

    kind: np.ndarray
    position: np.ndarray
    direction: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    power: np.ndarray
    radius: np.ndarray
    spot_cos_half: np.ndarray
    spot_smooth: np.ndarray
    sun_half_angle: np.ndarray
    name: tuple[str, ...] = ()
    soft_falloff: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = np.asarray(self.kind).reshape(-1).shape[0]
        fields = {
            "kind": (np.int32, (n,)),
            "position": (np.float32, (n, 3)),
            "direction": (np.float32, (n, 3)),
            "axis_u": (np.float32, (n, 3)),
            "axis_v": (np.float32, (n, 3)),
            "power": (np.float32, (n, 3)),
            "radius": (np.float32, (n,)),
            "spot_cos_half": (np.float32, (n,)),
            "spot_smooth": (np.float32, (n,)),
            "sun_half_angle": (np.float32, (n,)),
        }
        for key, (dtype, shape) in fields.items():
            arr = _as(f"Lights.{key}", getattr(self, key), dtype, shape)
            if arr.dtype.kind == "f":
                _finite(f"Lights.{key}", arr)
            object.__setattr__(self, key, arr)
        if np.any((self.kind < LIGHT_POINT) | (self.kind > LIGHT_TRIANGLE)):
            raise ValueError("Lights.kind: unknown light type")
        if np.any(self.power < 0) or np.any(self.radius < 0):
            raise ValueError("Lights.power and Lights.radius must be >= 0")
        soft = np.ones(n, bool) if self.soft_falloff is None else np.asarray(
            self.soft_falloff, bool).reshape(-1)
        if soft.shape[0] != n:
            raise ValueError(f"Lights.soft_falloff: expected {n} values, got {soft.shape[0]}")
        object.__setattr__(self, "soft_falloff", soft)
        names = tuple(self.name) or tuple(f"light{i}" for i in range(n))
        if len(names) != n:
            raise ValueError(f"Lights.name: expected {n} names, got {len(names)}")
        object.__setattr__(self, "name", names)

    @property
    def count(self) -> int:
        return int(self.kind.shape[0])

    @classmethod
    def empty(cls) -> Lights:
        z3 = np.zeros((0, 3), np.float32)
        z1 = np.zeros(0, np.float32)
        return cls(np.zeros(0, np.int32), z3, z3, z3, z3, z3, z1, z1, z1, z1)

    @classmethod
    def concatenate(cls, parts: list[Lights]) -> Lights:
        if not parts:
            return cls.empty()
        arrays = {k: np.concatenate([getattr(p, k) for p in parts]) for k in LIGHT_ARRAYS}
        names = tuple(n for p in parts for n in p.name)
        return cls(**arrays, name=names)


def make_light(kind: int, *, position=(0, 0, 0), direction=(0, 0, -1), axis_u=(0, 0, 0),
               axis_v=(0, 0, 0), power=(1, 1, 1), radius=0.0, spot_cos_half=-1.0,
               spot_smooth=0.0, sun_half_angle=0.0, soft_falloff: bool = True,
               name: str = "") -> Lights:
    """One light as a `Lights` table; a convenience for tests and scripts."""
    d = np.asarray(direction, np.float64)
    d = d / max(np.linalg.norm(d), 1e-30)
    return Lights(
        kind=np.array([kind], np.int32),
        position=np.array([position], np.float32),
        direction=np.array([d], np.float32),
        axis_u=np.array([axis_u], np.float32),
        axis_v=np.array([axis_v], np.float32),
        power=np.array([np.broadcast_to(np.asarray(power, np.float32), 3)], np.float32),
        radius=np.array([radius], np.float32),
        spot_cos_half=np.array([spot_cos_half], np.float32),
        spot_smooth=np.array([spot_smooth], np.float32),
        sun_half_angle=np.array([sun_half_angle], np.float32),
        soft_falloff=np.array([soft_falloff], bool),
        name=(name or f"light_{kind}",),
    )


@dataclass(frozen=True)
class SceneArrays:
    """Triangles with materials, plus lights and world, all in world space.

    - `triangle_vertices`: float32 (T, 3, 3), [triangle, corner, xyz].
    - `triangle_normals`: float32 (T, 3, 3), unit shading normal at each corner (smooth,
      flat or custom, as the mesh says). The geometric normal follows the winding
      (v1 - v0) x (v2 - v0), already flipped for negative-scale objects.
    - `triangle_material`: int32 (T,), row of `material_albedo` / `material_emission`.
    - `triangle_object`: int32 (T,), index into `object_names` (who the surface belongs to).
    - `material_albedo`: float32 (M, 3), linear diffuse albedo in [0, 1] (what the COLOR pass
      shows, specular layer already accounted for).
    - `material_emission`: float32 (M, 3), emitted radiance (strength * color).
    - `lights`: `Lights`.
    - `world_color`: float32 (3,), constant background radiance.
    - `object_names`: tuple of str, for messages.
    - `material_names`: tuple of str, for messages.
    - `albedo_maps`: `textures.AlbedoMaps` or None: materials whose albedo comes from an image
      texture or a color attribute (their `material_albedo` row is then a mean, for messages
      and summaries; surfels and receivers sample the map).
    """

    triangle_vertices: np.ndarray
    triangle_normals: np.ndarray
    triangle_material: np.ndarray
    material_albedo: np.ndarray
    material_emission: np.ndarray
    lights: Lights = field(default_factory=Lights.empty)
    world_color: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    triangle_object: np.ndarray | None = None
    object_names: tuple[str, ...] = ()
    material_names: tuple[str, ...] = ()
    albedo_maps: AlbedoMaps | None = None

    def __post_init__(self) -> None:
        tv = _as("triangle_vertices", self.triangle_vertices, np.float32, (-1, 3, 3))
        t = tv.shape[0]
        tn = _as("triangle_normals", self.triangle_normals, np.float32, (t, 3, 3))
        tm = _as("triangle_material", self.triangle_material, np.int32, (t,))
        albedo = _as("material_albedo", self.material_albedo, np.float32, (-1, 3))
        m = albedo.shape[0]
        emission = _as("material_emission", self.material_emission, np.float32, (m, 3))
        world = _as("world_color", self.world_color, np.float32, (3,))
        for name, arr in [("triangle_vertices", tv), ("triangle_normals", tn),
                          ("material_albedo", albedo), ("material_emission", emission),
                          ("world_color", world)]:
            _finite(name, arr)
        if t and (tm.min() < 0 or tm.max() >= m):
            raise ValueError(f"triangle_material: indices must lie in [0, {m}), "
                             f"got [{tm.min()}, {tm.max()}]")
        if np.any(albedo < 0) or np.any(albedo > 1):
            raise ValueError("material_albedo: values must lie in [0, 1]")
        if np.any(emission < 0) or np.any(world < 0):
            raise ValueError("material_emission and world_color must be >= 0")
        if above_max_emission(emission):
            raise ValueError(f"material_emission: values above {MAX_EMISSION:g} overflow the "
                             f"engine's 32-bit sums (max {float(emission.max()):g}); scale the "
                             f"emission down")
        to = self.triangle_object
        to = np.zeros(t, np.int32) if to is None else _as("triangle_object", to, np.int32, (t,))
        names = tuple(self.object_names)
        if not names:
            names = tuple(f"object{i}" for i in range(int(to.max()) + 1 if t else 0))
        if t and (to.min() < 0 or to.max() >= len(names)):
            raise ValueError("triangle_object: index outside object_names")
        mnames = tuple(self.material_names) or tuple(f"material{i}" for i in range(m))
        if not isinstance(self.lights, Lights):
            raise ValueError(f"lights: expected a Lights table, got {type(self.lights).__name__}")
        if self.albedo_maps is not None:
            maps = self.albedo_maps
            if not isinstance(maps, AlbedoMaps):
                raise ValueError(f"albedo_maps: expected AlbedoMaps, got {type(maps).__name__}")
            if maps.triangle_uv.shape[0] != t or maps.material_source.shape[0] != m:
                raise ValueError(f"albedo_maps: expected {t} triangles and {m} materials, got "
                                 f"{maps.triangle_uv.shape[0]} and "
                                 f"{maps.material_source.shape[0]}")
        for key, val in [("triangle_vertices", tv), ("triangle_normals", tn),
                         ("triangle_material", tm), ("material_albedo", albedo),
                         ("material_emission", emission), ("world_color", world),
                         ("triangle_object", to), ("object_names", names),
                         ("material_names", mnames)]:
            object.__setattr__(self, key, val)

    @property
    def triangle_count(self) -> int:
        return int(self.triangle_vertices.shape[0])

    def triangle_area(self) -> np.ndarray:
        """float64 (T,): area of each triangle."""
        v = self.triangle_vertices.astype(np.float64)
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) float64 (3,) over all triangle vertices (zeros for an empty scene)."""
        if not self.triangle_count:
            return np.zeros(3), np.zeros(3)
        v = self.triangle_vertices.reshape(-1, 3).astype(np.float64)
        return v.min(axis=0), v.max(axis=0)

    def albedo_at(self, triangle, bary) -> np.ndarray:
        """Diffuse albedo at barycentric points `bary` (float (N, 3)) of triangles `triangle`
        (int (N,)), textures sampled. float32 (N, 3)."""
        triangle = np.asarray(triangle, np.int64).reshape(-1)
        if self.albedo_maps is None:
            return self.material_albedo[self.triangle_material[triangle]]
        return self.albedo_maps.albedo_at(triangle, bary, self.triangle_material,
                                          self.material_albedo)

    def save_npz(self, path) -> None:
        """Write every array to one .npz (the GPU machine has no bpy: it bakes from these)."""
        extra = {f"lights_{k}": getattr(self.lights, k) for k in LIGHT_ARRAYS}
        if self.albedo_maps is not None:
            extra.update(self.albedo_maps.save_arrays())
        np.savez_compressed(
            path, triangle_vertices=self.triangle_vertices, triangle_normals=self.triangle_normals,
            triangle_material=self.triangle_material, material_albedo=self.material_albedo,
            material_emission=self.material_emission, world_color=self.world_color,
            triangle_object=self.triangle_object, object_names=np.array(self.object_names),
            material_names=np.array(self.material_names),
            lights_name=np.array(self.lights.name), **extra)

    @classmethod
    def load_npz(cls, path) -> SceneArrays:
        with np.load(path, allow_pickle=False) as f:
            lights = Lights(**{k[len("lights_"):]: f[k] for k in f.files
                               if k.startswith("lights_") and k != "lights_name"},
                            name=tuple(str(s) for s in f["lights_name"]))
            return cls(
                triangle_vertices=f["triangle_vertices"], triangle_normals=f["triangle_normals"],
                triangle_material=f["triangle_material"], material_albedo=f["material_albedo"],
                material_emission=f["material_emission"], lights=lights,
                world_color=f["world_color"], triangle_object=f["triangle_object"],
                object_names=tuple(str(s) for s in f["object_names"]),
                material_names=tuple(str(s) for s in f["material_names"]),
                albedo_maps=AlbedoMaps.load_arrays(f))


def robust_size(points: np.ndarray, total_area: float) -> float:
    """A length for the scene's scale: the diagonal of `points`' bounding box, but no more
    than the square root of the surface area, so one stray object far away (a forgotten
    triangle 10 km off) does not turn offsets and weights derived from it into kilometres."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if pts.shape[0] == 0:
        return 0.0
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    return min(diag, float(np.sqrt(total_area))) if total_area > 0 else diag


@dataclass(frozen=True)
class Receivers:
    """Shading points where the bake result is wanted (user order).

    - `position`: float32 (R, 3), world space, on the surface.
    - `normal`: float32 (R, 3), unit shading normal.
    - `albedo`: float32 (R, 3), diffuse albedo at the point (used by the COLOR pass).
    - `inset`: float32 (R, 3), optional: vector from the point toward the center of the faces it
      belongs to (vertex receivers). The bake moves each receiver a little along it, so a
      vertex on an edge does not lie in the plane of the neighboring wall (which it would see
      exactly edge-on). Zero = stay.
    - `geometric_normal`: float32 (R, 3), optional: unit normal of the face the point lies on
      (None: the shading normal). Light from below that plane does not count, as in Cycles:
      at a smooth-shaded edge the shading normal leans over the edge.
    """

    position: np.ndarray
    normal: np.ndarray
    albedo: np.ndarray
    inset: np.ndarray | None = None
    geometric_normal: np.ndarray | None = None

    def __post_init__(self) -> None:
        p = _as("Receivers.position", self.position, np.float32, (-1, 3))
        n = _as("Receivers.normal", self.normal, np.float32, (p.shape[0], 3))
        a = _as("Receivers.albedo", self.albedo, np.float32, (p.shape[0], 3))
        for name, arr in [("Receivers.position", p), ("Receivers.normal", n),
                          ("Receivers.albedo", a)]:
            _finite(name, arr)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "albedo", a)
        inset = np.zeros_like(p) if self.inset is None else _as(
            "Receivers.inset", self.inset, np.float32, (p.shape[0], 3))
        _finite("Receivers.inset", inset)
        object.__setattr__(self, "inset", inset)
        geo = n.copy() if self.geometric_normal is None else _as(
            "Receivers.geometric_normal", self.geometric_normal, np.float32, (p.shape[0], 3))
        _finite("Receivers.geometric_normal", geo)
        object.__setattr__(self, "geometric_normal", geo)

    @property
    def count(self) -> int:
        return int(self.position.shape[0])

    @classmethod
    def concatenate(cls, parts: list[Receivers]) -> Receivers:
        """All receivers of `parts`, in order."""
        if not parts:
            z = np.zeros((0, 3), np.float32)
            return cls(z, z, z)
        return cls(**{k: np.concatenate([getattr(p, k) for p in parts])
                      for k in ("position", "normal", "albedo", "inset", "geometric_normal")})
