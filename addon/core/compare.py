"""How far a bake is from a reference bake, object by object, and where.

Used by the compare command (`python -m addon.cli compare`), which bakes a scene with pbgi and
with Cycles, and by the accuracy suite's tests against committed Cycles references. Values are
per mesh corner (or per texel), RGB, in the units of Cycles' Diffuse bake.

- relative RMSE = ||x - r|| / ||r|| over the rows (RGB) of an object, or of all objects
  concatenated (the scene's number);
- mean ratio = mean(x) / mean(r) over an object's rows and channels;
- worst rows: the largest |x - r| (summed over RGB), with their positions when given;
- `error_colors`: a false-color map of the signed relative error per row, for an attribute or
  an image the user can look at (blue: pbgi darker, white: equal, red: pbgi brighter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WORST_ROWS = 5
"""Worst rows listed per object."""


@dataclass(frozen=True)
class ObjectError:
    """The error of one object's bake.

    - `name`: object name; `rows`: rows compared (corners or texels).
    - `mean`, `reference_mean`: float, mean over rows and RGB.
    - `ratio`: mean / reference_mean (inf when the reference is 0 and the bake is not).
    - `rel_rmse`: ||x - r|| / ||r||; `abs_rmse`: RMS of x - r over rows and channels.
    - `worst`: int64 (k,) row indices, largest |x - r| first; `worst_position`: float64 (k, 3)
      or None; `worst_value`, `worst_reference`: float64 (k, 3).
    """

    name: str
    rows: int
    mean: float
    reference_mean: float
    ratio: float
    rel_rmse: float
    abs_rmse: float
    worst: np.ndarray
    worst_position: np.ndarray | None
    worst_value: np.ndarray
    worst_reference: np.ndarray


@dataclass(frozen=True)
class Comparison:
    """Per-object errors plus the scene's: `objects` in the given order, `rel_rmse` and
    `ratio` over all rows of all objects."""

    objects: tuple[ObjectError, ...]
    rel_rmse: float
    ratio: float

    def by_name(self, name: str) -> ObjectError:
        for item in self.objects:
            if item.name == name:
                return item
        raise KeyError(name)

    def table(self, worst: bool = True) -> str:
        """A plain-text table: one row per object, the scene's total, then the worst rows."""
        head = f"{'object':24s} {'rows':>7s} {'pbgi':>9s} {'reference':>9s} {'ratio':>7s} " \
               f"{'rel RMSE':>9s}"
        lines = [head]
        for o in self.objects:
            lines.append(f"{o.name[:24]:24s} {o.rows:7d} {o.mean:9.4f} {o.reference_mean:9.4f} "
                         f"{o.ratio:7.3f} {o.rel_rmse:9.2%}")
        total = sum(o.rows for o in self.objects)
        lines.append(f"{'(all)':24s} {total:7d} {'':9s} {'':9s} {self.ratio:7.3f} "
                     f"{self.rel_rmse:9.2%}")
        if worst:
            lines.append("worst rows (object, row, position, pbgi, reference):")
            for o in sorted(self.objects, key=lambda o: -o.rel_rmse)[:3]:
                for k, row in enumerate(o.worst[:3]):
                    where = ("" if o.worst_position is None else
                             " at (" + ", ".join(f"{c:.3f}" for c in o.worst_position[k]) + ")")
                    lines.append(f"  {o.name} row {int(row)}{where}: "
                                 f"{_rgb(o.worst_value[k])} vs {_rgb(o.worst_reference[k])}")
        return "\n".join(lines)


def _rgb(v) -> str:
    return "(" + ", ".join(f"{c:.4f}" for c in v) + ")"


def _ratio(x: float, r: float) -> float:
    if r != 0.0:
        return x / r
    return 1.0 if x == 0.0 else float("inf")


def object_error(name: str, value, reference, position=None, worst: int = WORST_ROWS
                 ) -> ObjectError:
    """The error of `value` against `reference`, float (n, 3) each (extra channels ignored);
    `position`: optional float (n, 3), reported for the worst rows."""
    x = np.asarray(value, np.float64)[:, :3]
    r = np.asarray(reference, np.float64)[:, :3]
    if x.shape != r.shape:
        raise ValueError(f"{name}: {x.shape[0]} rows baked, the reference has {r.shape[0]}")
    diff = x - r
    norm = float(np.linalg.norm(r))
    rel = float(np.linalg.norm(diff)) / norm if norm > 0 else (
        0.0 if not np.any(diff) else float("inf"))
    order = np.argsort(-np.abs(diff).sum(axis=1), kind="stable")[:worst]
    pos = None if position is None else np.asarray(position, np.float64)[order]
    mean, ref_mean = (float(x.mean()), float(r.mean())) if x.size else (0.0, 0.0)
    return ObjectError(name=name, rows=int(x.shape[0]), mean=mean, reference_mean=ref_mean,
                       ratio=_ratio(mean, ref_mean), rel_rmse=rel,
                       abs_rmse=float(np.sqrt(np.mean(diff ** 2))) if x.size else 0.0,
                       worst=order.astype(np.int64), worst_position=pos,
                       worst_value=x[order], worst_reference=r[order])


def compare(values: dict[str, np.ndarray], reference: dict[str, np.ndarray],
            positions: dict[str, np.ndarray] | None = None) -> Comparison:
    """Per-object and whole-scene errors of `values` against `reference` (both dicts object
    name -> float (n, 3); objects in `reference`'s order; every one must be in `values`)."""
    missing = [name for name in reference if name not in values]
    if missing:
        raise KeyError(f"compare: no baked values for {', '.join(missing)}")
    objects = tuple(object_error(name, values[name], reference[name],
                                 None if positions is None else positions.get(name))
                    for name in reference)
    x = np.concatenate([np.asarray(values[n], np.float64)[:, :3] for n in reference])
    r = np.concatenate([np.asarray(reference[n], np.float64)[:, :3] for n in reference])
    norm = float(np.linalg.norm(r))
    rel = float(np.linalg.norm(x - r)) / norm if norm > 0 else 0.0
    return Comparison(objects, rel, _ratio(float(x.mean()), float(r.mean())))


ERROR_SCALE = 0.25
"""Relative error shown at full color by `error_colors` (25%)."""


def error_colors(value, reference, scale: float = ERROR_SCALE) -> np.ndarray:
    """False colors of the signed relative error per row: white where the two agree, toward
    blue where `value` is darker than `reference` and toward red where it is brighter, full at
    +-`scale`. Rows where both are 0 are white; the relative error uses the row's luminance
    (Rec. 709 weights) with a floor of 1% of the reference's mean, so black corners do not
    flash. float32 (n, 3) linear RGB."""
    lum = np.array([0.2126, 0.7152, 0.0722])
    x = np.asarray(value, np.float64)[:, :3] @ lum
    r = np.asarray(reference, np.float64)[:, :3] @ lum
    floor = max(0.01 * float(np.mean(r)) if r.size else 0.0, 1e-12)
    t = np.clip((x - r) / np.maximum(r, floor) / scale, -1.0, 1.0)
    out = np.ones((t.shape[0], 3))
    darker, brighter = t < 0, t > 0
    out[darker, 0] -= -t[darker]   # toward (0, 0, 1)
    out[darker, 1] -= -t[darker]
    out[brighter, 1] -= t[brighter]  # toward (1, 0, 0)
    out[brighter, 2] -= t[brighter]
    return out.astype(np.float32)
