"""The faster paths of reading and reporting give the very numbers of the plain ones.

Each is checked against the direct computation it replaces (numpy / scipy on whole
arrays): bit for bit, since renders and reports must not change.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from liverplan.cases import casefiles
from liverplan.outputs import render


def _masks(seed: int, shape):
    rng = np.random.default_rng(seed)
    # Blobs, so that the masks have insides, outsides and a boundary between them.
    noise = ndimage.gaussian_filter(rng.random(shape), 2.0)
    resected = (noise > np.quantile(noise, 0.7)).astype(np.uint8)
    remnant = ((noise < np.quantile(noise, 0.5)) * rng.integers(1, 3, shape)).astype(np.uint8)
    return rng, resected, remnant


@pytest.mark.parametrize("seed, shape, slab", [(0, (40, 30, 35), 32), (1, (70, 21, 9), 8), (2, (5, 50, 50), 3)])
def test_blur_near_points_is_the_whole_box_blur(seed, shape, slab):
    rng, resected, remnant = _masks(seed, shape)
    # Points everywhere, the box's corners and faces included (the mirror at the box's edge).
    points = rng.random((500, 3)) * (np.array(shape) - 1)
    points = np.vstack([points, [[0, 0, 0], np.array(shape) - 1.0, [0, shape[1] - 1.0, 2.5]]])
    whole = ndimage.gaussian_filter((resected > 0).astype(np.float32) - (remnant > 0).astype(np.float32), 1.0,
                                    truncate=4.0)
    expected = ndimage.map_coordinates(whole, points.T, order=1, mode="nearest")
    field = render._blur_near(resected, remnant, points, slab=slab)
    found = ndimage.map_coordinates(field, points.T, order=1, mode="nearest")
    np.testing.assert_array_equal(found, expected)


def test_blur_near_leaves_voxels_no_point_reads_at_zero():
    _, resected, remnant = _masks(3, (60, 20, 20))
    field = render._blur_near(resected, remnant, np.array([[5.5, 5.5, 5.5]]), slab=16)
    assert np.count_nonzero(field[:, :, :]) <= 16 * 6 * 6  # one slab, cut to the point's cell and reach
    assert np.all(field[30:] == 0)


@pytest.mark.parametrize("shape", [(1, 1, 1), (3, 4, 5), (70, 33, 41), (300, 20, 20)])
def test_boundary_faces_count_every_face(shape):
    mask = np.random.default_rng(sum(shape)).random(shape) > 0.6
    expected = sum(int(np.count_nonzero(np.diff(mask, axis=axis))) for axis in range(3))
    assert casefiles._boundary_faces(mask) == expected


@pytest.mark.parametrize("values", [[1, 2, 3, 4], [1, 2, 3], [2, 3], [1], [4, 1], [0, 1]])
def test_is_in_matches_isin(values):
    array = np.random.default_rng(4).integers(0, 5, (30, 20, 10)).astype(np.uint8)
    np.testing.assert_array_equal(casefiles._is_in(array, np.array(values)), np.isin(array, values))


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.bool_, np.uint16, np.int32])
def test_mask_of_a_label_array(dtype):
    rng = np.random.default_rng(5)
    binary = rng.integers(0, 2, (6, 7, 8)).astype(dtype)
    labels = rng.integers(0, 4, (6, 7, 8)).astype(np.uint8)
    for array, present in ((binary, [1]), (labels, [1, 2, 3])):
        for value in (None, *present):
            found = casefiles._mask(array, present, value)
            expected = array != 0 if value is None else array == value
            assert found.dtype == np.bool_
            np.testing.assert_array_equal(found, expected)
    # A one-byte 0/1 mask is viewed, not copied.
    if np.dtype(dtype).itemsize == 1:
        assert np.shares_memory(casefiles._mask(binary, [1], None), binary)
