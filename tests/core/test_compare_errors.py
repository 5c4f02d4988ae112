"""`addon.core.compare`: per-object errors, the scene's total, the worst rows, false colors."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.compare import ERROR_SCALE, compare, error_colors, object_error


def test_object_error_numbers_and_worst_rows():
    ref = np.ones((5, 3))
    val = ref.copy()
    val[3] = 2.0  # one row twice as bright
    pos = np.arange(15, dtype=float).reshape(5, 3)
    e = object_error("Box", val, ref, pos)
    assert e.rows == 5 and e.reference_mean == 1.0
    assert e.mean == pytest.approx(1.2) and e.ratio == pytest.approx(1.2)
    assert e.rel_rmse == pytest.approx(np.sqrt(3.0) / np.sqrt(15.0))
    assert e.worst[0] == 3
    np.testing.assert_array_equal(e.worst_position[0], pos[3])
    np.testing.assert_array_equal(e.worst_value[0], [2.0, 2.0, 2.0])


def test_compare_totals_over_all_objects_and_table():
    ref = {"A": np.ones((4, 3)), "B": np.full((2, 3), 2.0)}
    val = {"B": np.full((2, 3), 2.0), "A": np.full((4, 3), 1.1)}
    c = compare(val, ref)
    assert [o.name for o in c.objects] == ["A", "B"]
    assert c.by_name("B").rel_rmse == 0.0
    allx = np.concatenate([val["A"], val["B"]])
    allr = np.concatenate([ref["A"], ref["B"]])
    assert c.rel_rmse == pytest.approx(np.linalg.norm(allx - allr) / np.linalg.norm(allr))
    text = c.table()
    assert "A" in text and "(all)" in text and "worst rows" in text
    with pytest.raises(KeyError, match="C"):
        compare(val, {**ref, "C": np.ones((1, 3))})
    with pytest.raises(ValueError, match="rows"):
        object_error("A", np.ones((3, 3)), np.ones((4, 3)))


def test_zero_reference():
    assert object_error("Z", np.zeros((2, 3)), np.zeros((2, 3))).rel_rmse == 0.0
    assert object_error("Z", np.ones((2, 3)), np.zeros((2, 3))).ratio == float("inf")


def test_error_colors_white_blue_red():
    ref = np.ones((4, 3))
    val = np.array([[1, 1, 1], [0, 0, 0], [2, 2, 2], [1 + ERROR_SCALE / 2] * 3], float)
    c = error_colors(val, ref)
    np.testing.assert_allclose(c[0], [1, 1, 1])
    np.testing.assert_allclose(c[1], [0, 0, 1])  # darker: blue
    np.testing.assert_allclose(c[2], [1, 0, 0])  # brighter: red
    np.testing.assert_allclose(c[3], [1, 0.5, 0.5])  # half way to full red
    assert c.dtype == np.float32
