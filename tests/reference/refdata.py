"""Load the committed Cycles references (tests/reference/data/*.npz); no bpy needed.

    from tests.reference import refdata          # or put tests/reference on sys.path
    ref = refdata.load("cornell_indirect_b1")
    ref.objects                                  # ('BackWall', 'Ceiling', ...)
    ref.mean("Floor")                            # float64 (n_corners, 3): mean of the two halves
    ref.halves("Floor")                          # (a, b), float64 (n_corners, 3) each
    ref.positions("Floor"), ref.normals("Floor"), ref.areas("Floor")
    refdata.relative_rmse({"Floor": x, ...}, ref) # ||x - ref|| / ||ref|| over all corners
    refdata.noise_floor("cornell_indirect_b1")   # the reference's own relative error

Values are per mesh corner (loop), in mesh corner order, RGB, in the units of Cycles' Diffuse
bake for the reference's pass filter (`ref.meta["pass_filter"]`): E/pi for DIRECT or INDIRECT
without COLOR. Written by render_cycles.py, which documents every key.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DATA_DIR = Path(__file__).resolve().parent / "data"


def available():
    """Names of the references on disk."""
    return sorted(p.stem for p in DATA_DIR.glob("*.npz"))


@dataclass(frozen=True)
class Reference:
    name: str
    meta: dict
    arrays: dict  # key -> np.ndarray, as stored

    @property
    def objects(self):
        """Baked object names, in the order they were baked."""
        return tuple(self.meta["objects"])

    def halves(self, obj):
        """(a, b): the two independent halves, float64 (n_corners, 3)."""
        return (self.arrays[f"{obj}/a"].astype(np.float64),
                self.arrays[f"{obj}/b"].astype(np.float64))

    def mean(self, obj):
        """The reference: mean of the halves (2 x samples_per_half samples), float64 (n, 3)."""
        a, b = self.halves(obj)
        return 0.5 * (a + b)

    def positions(self, obj):
        """Corner world positions, float64 (n_corners, 3)."""
        return self.arrays[f"{obj}/P"].astype(np.float64)

    def normals(self, obj):
        """Corner world normals (unit), float64 (n_corners, 3)."""
        return self.arrays[f"{obj}/N"].astype(np.float64)

    def areas(self, obj):
        """Corner area weights in m^2 (a third of each triangle's area per corner), (n,)."""
        return self.arrays[f"{obj}/A"].astype(np.float64)

    def concatenated(self):
        """The reference over all objects, concatenated in `objects` order, (N, 3)."""
        return np.concatenate([self.mean(o) for o in self.objects])

    def samples(self):
        """Total samples of the reference (both halves)."""
        return 2 * int(self.meta["samples_per_half"])

    def lights(self):
        """The scene's lights as recorded at render time (list of dicts)."""
        return self.meta.get("lights", [])

    def table(self, key):
        """Extra arrays stored under `table/` (principled_color), as float64."""
        return self.arrays[f"table/{key}"].astype(np.float64)


def load(name):
    """Load tests/reference/data/<name>.npz."""
    path = DATA_DIR / f"{name}.npz"
    if not path.exists():
        raise FileNotFoundError(
            f"no Cycles reference {name!r} at {path}; render it with "
            f"tests/reference/render_cycles.py {name} (have: {', '.join(available())})")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return Reference(name, meta, arrays)


def _as_reference(ref):
    return load(ref) if isinstance(ref, str) else ref


def _stack(x, ref):
    """Concatenate x (dict object -> (n, 3), or an already concatenated array) in ref order."""
    if isinstance(x, dict):
        missing = [o for o in ref.objects if o not in x]
        if missing:
            raise KeyError(f"relative_rmse: no values for object(s) {missing} of {ref.name!r}")
        parts = []
        for o in ref.objects:
            v = np.asarray(x[o], np.float64)
            n = len(ref.arrays[f"{o}/a"])
            if v.shape[0] != n:
                raise ValueError(f"relative_rmse: {o!r} has {v.shape[0]} rows, the reference "
                                 f"{ref.name!r} has {n} corners")
            parts.append(v[:, :3])
        return np.concatenate(parts)
    return np.asarray(x, np.float64)[:, :3]


def relative_rmse(x, ref):
    """||x - ref|| / ||ref|| over all corners (RGB) of all objects concatenated.

    `x`: dict {object name: (n_corners, 3 or 4)} or an array already concatenated in
    `ref.objects` order; `ref`: a Reference (its mean is used), its name, or an array."""
    if isinstance(ref, (str, Reference)):
        ref = _as_reference(ref)
        x = _stack(x, ref)
        r = ref.concatenated()
    else:
        r = np.asarray(ref, np.float64)[:, :3]
        x = np.asarray(x, np.float64)[:, :3]
    if x.shape != r.shape:
        raise ValueError(f"relative_rmse: shapes differ, {x.shape} vs reference {r.shape}")
    return float(np.linalg.norm(x - r) / np.linalg.norm(r))


def noise_floor(name):
    """Relative RMSE between the two halves divided by 2: the expected relative error of their
    mean (each half has twice the variance of the mean, the difference four times)."""
    ref = _as_reference(name)
    a = np.concatenate([ref.halves(o)[0] for o in ref.objects])
    b = np.concatenate([ref.halves(o)[1] for o in ref.objects])
    norm = np.linalg.norm(0.5 * (a + b))
    if norm == 0.0:
        return float("inf")
    return float(np.linalg.norm(a - b) / norm / 2.0)
