"""The later bounces and their geometric tail (addon/core/bounces.py), on transport operators
with known answers: a uniform one (the furnace: every bounce exactly r times the last), one
that falls off slowly (every bounce gathered) and one whose ratio settles only after a few
bounces (the tail's error stays a small share of the tolerance)."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.bounces import (
    TAIL_TOLERANCE,
    TRUSTED_AFTER,
    bounce_power,
    later_bounces,
    tail_factor,
)

RNG = np.random.default_rng(11)
COUNT = 300
AREA = RNG.uniform(0.5, 2.0, COUNT)


def exact_sum(gather, first, albedo, count):
    total, bounce = np.zeros_like(first), first
    for k in range(count):
        bounce = albedo * gather(k, bounce)
        total += bounce
    return total


def test_uniform_fall_off_is_extrapolated_exactly_after_the_trusted_gathers():
    """Every gather returns the mean light (a closed box's uniform field): bounce k + 1 is
    albedo times bounce k everywhere, so the tail is exact, and with albedo 0.1 it is
    negligible once trusted."""
    albedo = np.full((COUNT, 3), 0.1, np.float32)
    first = RNG.uniform(0.5, 1.5, (COUNT, 3)).astype(np.float32)
    calls = []

    def gather(k, light):
        calls.append(k)
        mean = bounce_power(light, AREA) / AREA.sum()
        return np.tile(mean, (COUNT, 1)).astype(np.float32)

    got, gathered = later_bounces(gather, first, albedo, AREA, 7)
    assert gathered == TRUSTED_AFTER == len(calls)
    want = exact_sum(gather, first, albedo, 7)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_slow_fall_off_gathers_every_bounce():
    """Albedo 0.8 in a closed field: the bounces after the third still add far more than the
    tolerance, so all are gathered and the sum is the plain one."""
    albedo = np.full((COUNT, 3), 0.8, np.float32)
    first = RNG.uniform(0.5, 1.5, (COUNT, 3)).astype(np.float32)

    def gather(k, light):
        return np.tile(bounce_power(light, AREA) / AREA.sum(), (COUNT, 1)).astype(np.float32)

    got, gathered = later_bounces(gather, first, albedo, AREA, 7)
    assert gathered == 7
    np.testing.assert_allclose(got, exact_sum(gather, first, albedo, 7), rtol=1e-6)


def test_a_settling_operator_misses_a_small_share_of_the_tolerance():
    """A random positive operator (rows summing to 0.3: an open scene), whose bounces settle
    toward its dominant eigenvector: the extrapolated sum differs from the gathered one by a
    small share of TAIL_TOLERANCE of the total, per channel, and fewer gathers ran."""
    m = RNG.uniform(0.0, 1.0, (COUNT, COUNT))
    m *= 0.3 / m.sum(axis=1, keepdims=True)
    albedo = RNG.uniform(0.6, 0.9, (COUNT, 3)).astype(np.float32)
    first = RNG.uniform(0.0, 2.0, (COUNT, 3)).astype(np.float32)

    def gather(k, light):
        return (m @ light).astype(np.float32)

    got, gathered = later_bounces(gather, first, albedo, AREA, 7)
    want = exact_sum(gather, first, albedo, 7)
    assert gathered < 7
    total = bounce_power(first + want, AREA)
    miss = np.abs(bounce_power(got - want, AREA))
    assert np.all(miss <= 0.25 * TAIL_TOLERANCE * total), miss / total


def test_tail_factor_refuses_growth_and_a_large_tail():
    assert tail_factor(np.ones(3), np.full(3, 1.0), np.full(3, 10.0), 3) is None
    assert tail_factor(np.ones(3), np.full(3, 0.5), np.full(3, 10.0), 3) is None
    factor = tail_factor(np.ones(3), np.full(3, 0.01), np.full(3, 10.0), 3)
    np.testing.assert_allclose(factor, 0.01 + 1e-4 + 1e-6)
    np.testing.assert_array_equal(tail_factor(np.ones(3), np.ones(3), np.ones(3), 0), 0.0)
    # A channel without light (a red-only scene's green) never blocks the tail.
    factor = tail_factor(np.array([1.0, 0.0, 0.0]), np.array([0.01, 0.0, 0.0]),
                         np.array([10.0, 0.0, 0.0]), 2)
    assert factor == pytest.approx([0.01 + 1e-4, 0.0, 0.0])
