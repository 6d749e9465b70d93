"""Scanning only the triangles near the liver changes nothing the volumetry reads.

Oracle: the scan conversion of the whole mesh, restricted to the segments with an end in
the liver (the only ones the barrier, the sides and the leak check read), against the scan
of the triangles ``barrier.triangles_near`` keeps; and a direct block occupancy.
"""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import barrier, sides, volumetry
from liverplan.kernels.geometry import polydata_from_arrays


def _naive_blocks(values, lowest, block):
    shape = [-(-n // block) for n in values.shape]
    occupied = np.zeros(shape, bool)
    for k, j, i in np.argwhere(values >= lowest):
        occupied[k // block, j // block, i // block] = True
    return occupied


@pytest.mark.parametrize("shape", [(1, 1, 1), (4, 4, 4), (5, 9, 13), (17, 8, 23)])
def test_occupied_blocks_match_a_direct_count(shape):
    rng = np.random.default_rng(sum(shape))
    values = (rng.random(shape) < 0.02).astype(np.uint8) * rng.integers(1, 4, shape).astype(np.uint8)
    for lowest in (1, 2):
        expected = _naive_blocks(values, lowest, barrier.BLOCK)
        assert np.array_equal(barrier.occupied_blocks(values, lowest), expected)


def _segments_with_a_liver_end(crossings, grid, liver):
    keys, sums = sides.hit_segments(crossings, grid)
    lower, axis = np.divmod(keys, 3)
    upper = lower + grid.strides[axis]
    touching = liver[lower] | liver[upper]
    return keys[touching], sums[touching]


def _mesh(rng, kind):
    if kind == "small":  # triangles well under a voxel, near the liver's boundary (index space)
        direction = rng.normal(size=(6000, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        centres = np.array([12.0, 13.0, 9.0]) + direction * np.array([9.0, 6.0, 5.0]) * rng.uniform(0.7, 2.4, (6000, 1))
        centres[::7] = np.round(centres[::7])  # vertices on lattice points
        points = np.concatenate([centres, centres + rng.normal(0, 0.6, (6000, 3)), centres + rng.normal(0, 0.6, (6000, 3))])
        triangles = np.stack([np.arange(6000), np.arange(6000) + 6000, np.arange(6000) + 12000], 1)
    else:  # a few large triangles crossing the whole grid
        points = rng.random((40, 3)) * 44 - 7
        triangles = rng.integers(0, 40, (60, 3))
    return points, triangles


@pytest.mark.parametrize("kind", ["small", "large"])
def test_triangles_near_keep_every_crossing_of_a_liver_segment(kind):
    rng = np.random.default_rng(7 if kind == "small" else 8)
    size = np.array([30, 26, 22])  # (i, j, k)
    k, j, i = np.meshgrid(*(np.arange(n) for n in size[::-1]), indexing="ij")
    labels = ((((i - 12) / 9.0) ** 2 + ((j - 13) / 6.0) ** 2 + ((k - 9) / 5.0) ** 2) <= 1).astype(np.uint8)
    labels[2:4, 20:22, 25:27] = 2  # a detached islet: blocks far from the main body
    liver = labels.ravel() >= 1
    grid = sides.VoxelGrid(size)
    points, triangles = _mesh(rng, kind)
    whole = barrier.surface_crossings(points, triangles, size)
    kept = barrier.triangles_near(points, triangles, barrier.occupied_blocks(labels, 1))
    if kind == "small":
        assert 0 < len(kept) < len(triangles)  # the test says something about the filter
    near = barrier.surface_crossings(points, triangles[kept], size)
    expected_keys, expected_sums = _segments_with_a_liver_end(whole, grid, liver)
    keys, sums = _segments_with_a_liver_end(near, grid, liver)
    assert np.array_equal(keys, expected_keys) and np.array_equal(sums, expected_sums)
    marked = np.unique(grid.flat(whole.marked))
    marked_near = np.unique(grid.flat(near.marked))
    assert np.array_equal(marked[liver[marked]], marked_near[liver[marked_near]])
    on_centre = np.unique(grid.flat(whole.marked[whole.on_centre]))
    on_centre_near = np.unique(grid.flat(near.marked[near.on_centre]))
    assert np.array_equal(on_centre[liver[on_centre]], on_centre_near[liver[on_centre_near]])


def test_masks_are_images_built_once_on_first_read():
    """Kept as the liver box's codes, a mask read is the full-size image, the same object again."""
    k, j, i = np.meshgrid(np.arange(30), np.arange(34), np.arange(40), indexing="ij")
    array = ((((i - 20) / 15.0) ** 2 + ((j - 17) / 12.0) ** 2 + ((k - 15) / 11.0) ** 2) <= 1).astype(np.uint8)
    label = sitk.GetImageFromArray(array)
    label.SetSpacing((1.5, 1.0, 1.2))
    label.SetOrigin((-3.0, 2.0, 1.0))
    x = -3.0 + 1.5 * 23.3  # a plane across the whole image, between voxel centres
    corners = np.array([(x, -50.0, -50.0), (x, 100.0, -50.0), (x, 100.0, 100.0), (x, -50.0, 100.0)])
    surface = polydata_from_arrays(corners, np.array([(0, 1, 2), (0, 2, 3)]))
    result = volumetry.resection_volumes(label, surface, seeds=[(-3.0 + 1.5 * 30, 19.0, 19.0)])
    resected, remnant = result.resected_mask, result.remnant_mask
    assert isinstance(resected, sitk.Image) and result.resected_mask is resected
    assert resected.GetSize() == label.GetSize() and resected.GetSpacing() == label.GetSpacing()
    assert resected.GetOrigin() == label.GetOrigin() and resected.GetDirection() == label.GetDirection()
    liver = array >= 1
    expected = liver & (i > 23)
    assert np.array_equal(sitk.GetArrayFromImage(resected) > 0, expected)
    assert np.array_equal(sitk.GetArrayFromImage(remnant) > 0, liver & ~expected)
    assert result.resected_voxels == int(expected.sum())


@pytest.mark.parametrize("kind", ["small", "large"])
def test_scan_of_the_near_triangles_in_one_pass_keeps_every_crossing_of_a_liver_segment(kind):
    # surface_crossings(occupied=...) decides the near triangles and their lattice lines
    # from integer codes per vertex, and takes the lines of large triangles by blocks
    # (dropping those far from liver blocks). Oracle: the scan of the whole mesh,
    # restricted to the segments with a liver end, as in the test above.
    rng = np.random.default_rng(11 if kind == "small" else 12)
    size = np.array([30, 26, 22])
    k, j, i = np.meshgrid(*(np.arange(n) for n in size[::-1]), indexing="ij")
    labels = ((((i - 12) / 9.0) ** 2 + ((j - 13) / 6.0) ** 2 + ((k - 9) / 5.0) ** 2) <= 1).astype(np.uint8)
    labels[2:4, 20:22, 25:27] = 2
    liver = labels.ravel() >= 1
    grid = sides.VoxelGrid(size)
    occupied = barrier.occupied_blocks(labels, 1)
    points, triangles = _mesh(rng, kind)
    points[::11] = np.round(points[::11] * 2) / 2  # vertices on lattice lines and half-way
    points[::13] += np.array([0.0, 1e-12, -1e-12])  # within the slack of an integer
    far = points[::17] * 40 - 300  # far outside the grid, on both sides
    points = np.concatenate([points, far])
    triangles = np.concatenate([triangles, len(points) - len(far) + rng.integers(0, len(far), (40, 3))])
    for flip in (False, True):
        whole = barrier.surface_crossings(points, triangles, size, flip=flip)
        found = barrier.surface_crossings(points, triangles, size, flip=flip, occupied=occupied)
        assert 0 < len(found.axis) and (kind == "small" or len(found.axis) < len(whole.axis))
        expected_keys, expected_sums = _segments_with_a_liver_end(whole, grid, liver)
        keys, sums = _segments_with_a_liver_end(found, grid, liver)
        assert np.array_equal(keys, expected_keys) and np.array_equal(sums, expected_sums)
        for subset in (slice(None), "centre"):
            rows_whole = whole.on_centre if subset == "centre" else slice(None)
            rows_found = found.on_centre if subset == "centre" else slice(None)
            marked = np.unique(grid.flat(whole.marked[rows_whole]))
            marked_found = np.unique(grid.flat(found.marked[rows_found]))
            assert np.array_equal(marked[liver[marked]], marked_found[liver[marked_found]])
        # Every crossing kept is one of the whole scan's (same point, sign, marked voxel).
        def rows(c):
            return {(int(a), *np.round(x, 12), int(s), *m) for a, x, s, m in zip(c.axis, c.index, c.sign, c.marked)}

        assert rows(found) <= rows(whole)


def test_segment_set_membership_matches_the_sorted_keys():
    rng = np.random.default_rng(5)
    n_voxels = 5000
    keys = np.unique(rng.integers(0, 3 * n_voxels, 2000))
    queries = np.concatenate([keys, rng.integers(0, 3 * n_voxels, 4000)])
    segments = sides.SegmentSet(keys, n_voxels)
    assert np.array_equal(sides.is_touched(queries, segments), sides.is_touched(queries, keys))
    others = np.unique(rng.integers(0, 3 * n_voxels, 500))
    shared = sides.SegmentSet(others, n_voxels, bits=segments.bits)
    assert np.array_equal(shared.contains(queries), np.isin(queries, np.union1d(keys, others)))
    shared.remove(others)
    segments.remove(keys)
    assert not segments.bits.any()
