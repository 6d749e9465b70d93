"""The sphere defines the plan: P_I anywhere on it, a skirt that never folds back over the
patch, a leak check that finds every growth across the surface, voxel-size invariance.

Oracles: the same sphere given by different P_I must give the same numbers exactly; the
skirt's triangles keep the patch's orientation on the sphere; a region grown across a
holed or folded planar barrier is told by an independent test (grown voxels on the far
side of the plane); plans at 1, 0.75 and 0.5 mm voxels are all valid and agree.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk
from hypothesis import given, settings
from hypothesis import strategies as st

from liverplan import barrier, distance, extension, geometry, phantom, plan_resection, sides

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))


def _rotated(p_internal, p_external, degrees: float, about=(0.0, 0.0, 1.0)) -> np.ndarray:
    """P_I moved along the sphere (centre P_E) by ``degrees``."""
    radius = np.linalg.norm(p_internal - p_external)
    axis = (p_internal - p_external) / radius
    helper = np.cross(axis, about)
    helper /= np.linalg.norm(helper)
    angle = np.radians(degrees)
    return p_external + radius * (np.cos(angle) * axis + np.sin(angle) * helper)


def _skirt_inversions(plan, p_external) -> tuple[int, int]:
    """(skirt triangles facing against the patch on the sphere, patch triangles doing so)."""
    count_u, count_v = plan.parameters.mesh_resolution
    points, triangles = geometry.points_of(plan.surface_mesh), geometry.triangles_of(plan.surface_mesh)
    patch = 2 * (count_u - 1) * (count_v - 1)

    def facing(rows):
        corners = points[rows]
        normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        return np.sign(np.einsum("ij,ij->i", normal, corners.mean(axis=1) - p_external))

    patch_sign = np.sign(facing(triangles[:patch]).sum())
    return int(np.sum(facing(triangles[patch:]) != patch_sign)), int(np.sum(facing(triangles[:patch]) != patch_sign))


@pytest.fixture(scope="module")
def case():
    return phantom.ellipsoid_case(
        (60, 45, 40), tumours=(((30.0, -8.0, 10.0), 8.0),), spacing_mm=(1.0, 1.0, 1.0), resolution=128
    )


@pytest.fixture(scope="module")
def sphere(case):
    centre = case.truth["tumour_centres_mm"][0]
    p_external = centre + np.array([45.0, 0.0, 0.0])
    radius = np.linalg.norm(geometry.points_of(case.tumours[0]) - p_external, axis=1).max() + 10.0
    return p_external + radius * (centre - p_external) / np.linalg.norm(centre - p_external), p_external


@pytest.mark.parametrize("degrees", [25.0, 60.0, 120.0])
def test_plan_does_not_depend_on_where_p_internal_lies_on_the_sphere(case, sphere, degrees):
    p_internal, p_external = sphere
    reference = plan_resection(case, p_internal=p_internal, p_external=p_external, mesh_resolution=(100, 100))
    moved = _rotated(p_internal, p_external, degrees)
    assert np.linalg.norm(moved - p_external) == pytest.approx(np.linalg.norm(p_internal - p_external))
    outside = distance.signed_distances(moved[None], case.liver)[0] > 0
    assert outside or degrees < 60.0  # the far positions are outside the liver
    again = plan_resection(case, p_internal=moved, p_external=p_external, mesh_resolution=(100, 100))
    assert again.volumes["resected_voxels" if "resected_voxels" in again.volumes else "resected_ml"] == (
        reference.volumes["resected_voxels" if "resected_voxels" in reference.volumes else "resected_ml"]
    )
    assert again.margins[0].min_mm == pytest.approx(reference.margins[0].min_mm, abs=1e-6)
    assert len(again.vessel_contacts) == len(reference.vessel_contacts)


def test_skirt_never_folds_back_over_the_patch(case, sphere):
    p_internal, p_external = sphere
    for degrees in (0.0, 120.0):
        plan = plan_resection(
            case, p_internal=_rotated(p_internal, p_external, degrees), p_external=p_external,
            mesh_resolution=(100, 100),
        )
        skirt, _ = _skirt_inversions(plan, p_external)
        assert skirt == 0
        # And the skirt stays beyond the edge: every skirt vertex is farther from the
        # patch's centre (on the sphere) than the edge vertex it continues.
        count_u, count_v = plan.parameters.mesh_resolution
        points = geometry.points_of(plan.surface_mesh)
        edge_count = 2 * (count_u - 1) + 2 * (count_v - 1)
        patch = points[: count_u * count_v]
        centre = patch[(count_u // 2) * count_v + count_v // 2]
        rings = points[count_u * count_v:].reshape(-1, edge_count, 3)
        i, j = extension.grid_boundary(count_u, count_v)
        edge = patch[i * count_v + j]
        gaps = np.linalg.norm(rings - centre, axis=2) - np.linalg.norm(edge - centre, axis=1)
        assert gaps.min() > 0


@pytest.mark.slow
@pytest.mark.parametrize("spacing", [1.0, 0.75, 0.5])
def test_validity_does_not_flip_with_the_voxel_size(case, sphere, spacing):
    p_internal, p_external = sphere
    plan = plan_resection(
        case, p_internal=_rotated(p_internal, p_external, 120.0), p_external=p_external, spacing_mm=spacing,
        mesh_resolution=(100, 100),
    )
    reference = plan_resection(case, p_internal=p_internal, p_external=p_external, spacing_mm=1.0,
                               mesh_resolution=(100, 100))
    assert not plan.margins[0].cuts_tumour
    # Volumes agree to the voxelisation's error (a shell of one voxel over the cut).
    assert plan.volumes["resected_ml"] == pytest.approx(reference.volumes["resected_ml"], rel=0.03)
    assert plan.volumes["total_ml"] == pytest.approx(case.truth["liver_ml"], rel=0.02)


@pytest.mark.data
@pytest.mark.slow
def test_liver_case_a_sphere_defines_the_plan(case_a):
    from bench_plan import case_a_reference_points

    p_internal, p_external = case_a_reference_points(case_a)
    reference = plan_resection(case_a, p_internal=p_internal, p_external=p_external, power=0.99)
    moved = _rotated(p_internal, p_external, 75.0)
    assert distance.signed_distances(moved[None], case_a.liver)[0] > 10.0  # P_I well outside the liver
    again = plan_resection(case_a, p_internal=moved, p_external=p_external, power=0.99)
    assert again.volumes["resected_ml"] == reference.volumes["resected_ml"]
    assert again.margins[0].min_mm == pytest.approx(reference.margins[0].min_mm, abs=1e-6)


@pytest.mark.data
@pytest.mark.slow
@pytest.mark.parametrize("spacing", [0.75, 0.5])
def test_liver_case_a_validity_does_not_flip_with_the_voxel_size(case_a, spacing):
    from bench_plan import case_a_reference_points

    p_internal, p_external = case_a_reference_points(case_a)
    reference = plan_resection(case_a, p_internal=p_internal, p_external=p_external, power=0.99, spacing_mm=1.0)
    plan = plan_resection(case_a, p_internal=p_internal, p_external=p_external, power=0.99, spacing_mm=spacing)
    assert plan.volumes["resected_ml"] == pytest.approx(reference.volumes["resected_ml"], rel=0.02)
    assert plan.margins[0].min_mm == pytest.approx(reference.margins[0].min_mm, abs=0.05)


# --- the leak check: every region grown across a holed or folded barrier is found --------


def _sheet(normal, offset, extent, step, *, reverse=False, hole=None, keep=None):
    """A planar triangle sheet {x . normal = offset} over a square of half-size ``extent``
    about the grid's middle, optionally without the triangles within a disk (``hole`` =
    (centre_u, centre_v, radius)) or only those in a rectangle (``keep`` = (u0, u1, v0, v1))."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    first = np.cross(normal, np.eye(3)[int(np.argmin(np.abs(normal)))])
    first /= np.linalg.norm(first)
    second = np.cross(normal, first)
    middle = np.full(3, 12.0)
    base = middle + (offset - middle @ normal) * normal
    u = np.arange(-extent, extent + 1e-9, step)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    points = base + uu[..., None] * first + vv[..., None] * second
    n = len(u)
    index = np.arange(n * n).reshape(n, n)
    a, b, c, d = index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]
    triangles = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    flat = points.reshape(-1, 3)
    centre_uv = np.column_stack([(flat - base) @ first, (flat - base) @ second])[triangles].mean(axis=1)
    chosen = np.ones(len(triangles), bool)
    if hole is not None:
        chosen &= np.hypot(centre_uv[:, 0] - hole[0], centre_uv[:, 1] - hole[1]) > hole[2]
    if keep is not None:
        chosen &= (centre_uv[:, 0] > keep[0]) & (centre_uv[:, 0] < keep[1])
        chosen &= (centre_uv[:, 1] > keep[2]) & (centre_uv[:, 1] < keep[3])
    triangles = triangles[chosen]
    if reverse:
        triangles = triangles[:, ::-1]
    return flat, triangles, normal


@settings(max_examples=80, deadline=None, derandomize=True)
@given(
    tilt=st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)),
    offset=st.floats(-1.0, 1.0),
    hole=st.one_of(st.none(), st.tuples(st.floats(-8, 8), st.floats(-8, 8), st.floats(0.2, 6.0))),
    fold=st.one_of(st.none(), st.tuples(st.floats(0.05, 3.0), st.floats(-10, 0), st.floats(0, 10))),
    spacing=st.sampled_from([(1.0, 1.0, 1.0), (0.75, 0.75, 0.75), (1.0, 0.8, 0.6)]),
)
def test_leak_check_finds_every_growth_across_a_holed_or_folded_barrier(tilt, offset, hole, fold, spacing):
    size = (24, 24, 24)
    image = sitk.Image(size, sitk.sitkUInt8)
    image.SetSpacing(spacing)
    normal = np.array([tilt[0], tilt[1], 1.0])
    normal /= np.linalg.norm(normal)
    # The sheet through the grid's middle (in index space, then mapped to physical).
    points, triangles, unit = _sheet(normal, 12.0 * normal.sum() + offset, 30.0, 0.7, hole=hole)
    if fold is not None:
        # A reversed second sheet a fraction of a voxel away over part of the first: a fold.
        depth, low, high = fold
        extra_points, extra, _ = _sheet(normal, 12.0 * normal.sum() + offset + depth, 30.0, 0.7, reverse=True,
                                        keep=(low, high, -30.0, 30.0))
        triangles = np.vstack([triangles, extra + len(points)])
        points = np.vstack([points, extra_points])
    index_points = points  # the sheet is built in index space
    grid = sides.VoxelGrid(size)
    crossings = barrier.surface_crossings(index_points, triangles, size)
    barrier_flags = np.zeros(grid.size.prod(), bool)
    barrier_flags[grid.flat(crossings.marked)] = True
    liver = np.ones_like(barrier_flags)
    work = np.where(barrier_flags, 2, 1).astype(np.uint8).reshape(size[::-1])
    # Seed on the negative side, far from the sheet.
    coords = grid.coords(np.arange(grid.size.prod())).astype(float)
    side = coords @ unit - (12.0 * normal.sum() + offset)
    seed = int(np.flatnonzero((side < -6.0) & ~barrier_flags)[0])
    grown_image = sitk.ConnectedThreshold(
        sitk.GetImageFromArray(work), seedList=[tuple(int(v) for v in grid.coords(np.array([seed]))[0])],
        lower=1, upper=1, replaceValue=1, connectivity=sitk.ConnectedThresholdImageFilter.FaceConnectivity,
    )
    grown = sitk.GetArrayFromImage(grown_image).ravel() > 0
    # Independent verdict: the growth reached a voxel beyond the plane (every non-barrier
    # voxel there lies more than 0.87 voxel above it; a pocket under a fold counts: the
    # growth went through a hole of the plane to get there).
    truth = bool(np.any(grown & (side > 0.5)))
    hit_keys, hit_sums = sides.hit_segments(crossings, grid)
    found = sides.leak_crossings(crossings, grid, hit_keys, hit_sums, liver, barrier_flags, grown)
    assert (len(found) > 0) == truth
