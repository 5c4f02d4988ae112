"""The later bounces of light between the surfels, and when the rest need not be gathered.

How it works
------------
Bounce k + 1 is the albedo times the light gathered from bounce k (`later_bounces`' `gather`).
Once light has spread over the scene, each bounce is close to a fixed fraction r of the one
before it, per channel, everywhere: the transport operator's dominant eigenvalue (in the
furnace, a closed box, exactly its albedo). So after each gather from the second on, the power
of the last bounce over the one before it (area-weighted sums, per channel) gives r, and the
bounces still to come are close to the last one times r + r^2 + ... + r^m. When that tail adds
less than TAIL_TOLERANCE of the light summed so far in every channel, it is added in that
form instead of gathered: an open yard's bounces fall off about fivefold each, and the light
of its later bounces is a few tenths of a percent of the whole, so the error this makes is a
fraction of that (none at all where the fraction is exact). A closed room's bounces fall off
slowly, and every one of them is gathered. docs/design.md section 7 has the measurements.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

TAIL_TOLERANCE = 0.002
"""The bounces not yet gathered are extrapolated once they would add less than this share of
the light summed so far, in every channel."""
TRUSTED_AFTER = 2
"""Gathers before the ratio of two bounces is trusted: the first gathered bounce (the second
bounce) still has the shape of the direct light, the third is spread."""


def bounce_power(light: np.ndarray, area: np.ndarray) -> np.ndarray:
    """float64 (3,): the power of surfel radiance `light` (S, 3) over surfel `area` (S,), up
    to a constant (pi): sum of area times radiance, per channel."""
    return np.asarray(area, np.float64) @ np.asarray(light, np.float64)


def tail_factor(previous: np.ndarray, last: np.ndarray, summed: np.ndarray,
                remaining: int) -> np.ndarray | None:
    """r + r^2 + ... + r^remaining per channel (float64 (3,)), r = `last` / `previous` (the
    powers of the last two bounces), when the tail `last` times that adds less than
    TAIL_TOLERANCE of `summed` (the power of the light summed so far) in every channel; None
    when it would add more, or the bounces do not fall off (r >= 1)."""
    previous, last, summed = (np.asarray(v, np.float64) for v in (previous, last, summed))
    if remaining <= 0:
        return np.zeros(3)
    ratio = np.divide(last, previous, out=np.zeros(3), where=previous > 0)
    if np.any(ratio >= 1.0):
        return None
    powers = ratio[None, :] ** np.arange(1, remaining + 1)[:, None]
    factor = powers.sum(axis=0)
    small = last * factor <= TAIL_TOLERANCE * summed
    return factor if bool(np.all(small | (last <= 0))) else None


def later_bounces(gather: Callable[[int, np.ndarray], np.ndarray], first: np.ndarray,
                  albedo: np.ndarray, area: np.ndarray, count: int,
                  summed: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """The sum of bounces 2 .. count + 1 after `first` (float32 (S, 3), the first bounce's
    surfel radiance): bounce k + 2 = `albedo` * gather(k, bounce k + 1), where `gather(k,
    light)` returns the light (S, 3) the surfels gather from surfel radiance `light`; the
    tail is extrapolated once negligible (module docstring). `summed`: the radiance summed so
    far (default `first`), for the tolerance. Returns (float32 (S, 3), the gathers run)."""
    total = np.zeros_like(first, dtype=np.float32)
    summed_power = bounce_power(first if summed is None else summed, area)
    bounce, power = first, bounce_power(first, area)
    for k in range(count):
        bounce = (albedo * gather(k, bounce)).astype(np.float32)
        total += bounce
        new_power = bounce_power(bounce, area)
        summed_power = summed_power + new_power
        if k + 1 >= TRUSTED_AFTER and k + 1 < count:
            factor = tail_factor(power, new_power, summed_power, count - k - 1)
            if factor is not None:
                total += bounce * factor.astype(np.float32)
                return total, k + 1
        power = new_power
    return total, count
