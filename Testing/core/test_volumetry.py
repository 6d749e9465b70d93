"""Volumetry (METHOD.md section 5): analytic volumes, exact voxel partition, gap-free
barrier, leak detection and clear errors.

Oracles: analytic cap and lens volumes; the voxel centres on each side of a plane (an exact
discrete truth); scipy connected components; VTK's signed distance for closed meshes.
"""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from liverplan import phantom
from liverplan.errors import InputError, InvalidPlanError, ResectionLeakError
from liverplan.kernels.barrier import barrier_mask
from liverplan.kernels.geometry import index_to_physical, polydata_from_arrays
from liverplan.stages.margins import signed_distances
from liverplan.stages.volumetry import resection_volumes

SEMI_AXES = np.array([60.0, 45.0, 40.0])
TUMOUR = ((25.0, -10.0, 5.0), 10.0)


def plane_patch(point, normal, half_mm: float, resolution: int, *, spin: float = 0.0):
    """Square grid of triangles centred at ``point``, wound so that their normal is ``normal``."""
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    helper = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    u, v = np.cos(spin) * u + np.sin(spin) * v, -np.sin(spin) * u + np.cos(spin) * v
    s = np.linspace(-half_mm, half_mm, resolution)
    grid = np.asarray(point, dtype=np.float64) + s[:, None, None] * u + s[None, :, None] * v
    i, j = np.meshgrid(np.arange(resolution - 1), np.arange(resolution - 1), indexing="ij")
    a = (i * resolution + j).ravel()
    r = resolution
    triangles = np.concatenate([np.stack([a, a + r, a + r + 1], 1), np.stack([a, a + r + 1, a + 1], 1)])
    points = grid.reshape(-1, 3)
    first = np.cross(
        points[triangles[0, 1]] - points[triangles[0, 0]], points[triangles[0, 2]] - points[triangles[0, 0]]
    )
    if first @ normal < 0:
        triangles = triangles[:, ::-1]
    return polydata_from_arrays(points, triangles)


def sphere_cap(centre, radius: float, axis, max_angle: float, *, rings: int = 90, sectors: int = 180):
    """Part of a sphere within ``max_angle`` (radians) of ``axis``, normals pointing outward."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    theta = np.linspace(0.0, max_angle, rings + 1)[1:]
    phi = np.linspace(0.0, 2 * np.pi, sectors, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    directions = np.cos(t)[..., None] * axis + np.sin(t)[..., None] * (
        np.cos(p)[..., None] * u + np.sin(p)[..., None] * v
    )
    points = np.concatenate([[axis], directions.reshape(-1, 3)]) * radius + np.asarray(centre)
    ring = lambda k: 1 + k * sectors + np.arange(sectors)  # noqa: E731
    fan = np.stack([np.zeros(sectors, int), ring(0), np.roll(ring(0), -1)], 1)
    quads = []
    for k in range(rings - 1):
        a, b = ring(k), ring(k + 1)
        quads += [np.stack([a, b, np.roll(b, -1)], 1), np.stack([a, np.roll(b, -1), np.roll(a, -1)], 1)]
    triangles = np.concatenate([fan] + quads)
    first = np.cross(
        points[triangles[0, 1]] - points[triangles[0, 0]], points[triangles[0, 2]] - points[triangles[0, 0]]
    )
    if first @ (points[triangles[0]].mean(axis=0) - centre) < 0:
        triangles = triangles[:, ::-1]
    return polydata_from_arrays(points, triangles)


def voxel_centres(image: sitk.Image) -> np.ndarray:
    """Physical centres in numpy (k, j, i) order, shape (nz, ny, nx, 3)."""
    size = image.GetSize()
    k, j, i = np.meshgrid(*(np.arange(n) for n in size[::-1]), indexing="ij")
    return index_to_physical(image, np.stack([i, j, k], axis=-1).reshape(-1, 3)).reshape(size[::-1] + (3,))


def ellipsoid_cap_ml(semi_axes, normal, offset) -> float:
    """Volume of {x / a in the unit ball, n . x >= offset} (an affine image of a sphere cap)."""
    scaled = np.asarray(normal) * semi_axes
    height = 1.0 - offset / np.linalg.norm(scaled)
    return float(np.prod(semi_axes) * np.pi * height**2 * (3.0 - height) / 3.0 / 1000.0)


def mask_array(image: sitk.Image) -> np.ndarray:
    return sitk.GetArrayFromImage(image).astype(bool)


@pytest.fixture(scope="module")
def ellipsoid_1mm():
    return phantom.ellipsoid_case(SEMI_AXES, tumours=(TUMOUR,), vessels=False).labelmap()


def test_plane_cut_of_ellipsoid_matches_cap_volume_at_1mm(ellipsoid_1mm):
    label = ellipsoid_1mm
    cut_x = 4.37  # tumour side: x > cut_x; normals point to the remnant (-x)
    result = resection_volumes(label, plane_patch((cut_x, 0, 0), (-1, 0, 0), 80.0, 81))
    cap = ellipsoid_cap_ml(SEMI_AXES, (1, 0, 0), cut_x)
    assert abs(result.resected_ml - cap) / cap < 0.005
    array = sitk.GetArrayFromImage(label)
    liver = array >= 1
    # Exact discrete truth: the liver voxels whose centre is on the tumour side.
    on_tumour_side = liver & (voxel_centres(label)[..., 0] > cut_x)
    assert result.resected_voxels == int(on_tumour_side.sum())
    assert np.array_equal(mask_array(result.resected_mask), on_tumour_side)
    assert result.resected_voxels + result.remnant_voxels == result.total_voxels == int(liver.sum())
    assert np.array_equal(mask_array(result.remnant_mask), liver & ~on_tumour_side)
    voxel_ml = np.prod(label.GetSpacing()) / 1000.0
    assert result.tumour_ml == pytest.approx((array == 2).sum() * voxel_ml)
    assert result.remnant_percent == pytest.approx(100.0 * result.remnant_ml / result.total_ml)
    assert result.barrier_voxels > 0 and result.warnings == ()
    assert np.linalg.norm(result.seeds_used[0] - TUMOUR[0]) < 2.0


def test_surface_orientation_does_not_change_the_volumes(ellipsoid_1mm):
    forward = resection_volumes(ellipsoid_1mm, plane_patch((4.37, 0, 0), (-1, 0, 0), 80.0, 41))
    backward = resection_volumes(ellipsoid_1mm, plane_patch((4.37, 0, 0), (1, 0, 0), 80.0, 41))
    assert forward.resected_voxels == backward.resected_voxels


def test_oblique_anisotropic_grid_matches_cap_volume():
    rotation = sitk.Euler3DTransform((0, 0, 0), 0.3, -0.2, 0.5).GetMatrix()
    case = phantom.ellipsoid_case(
        SEMI_AXES, tumours=(TUMOUR,), spacing_mm=(0.7, 0.7, 2.5), direction=rotation, vessels=False
    )
    label = case.labelmap()
    normal = np.array([0.8, 0.3, -0.2])
    normal /= np.linalg.norm(normal)
    offset = 6.1  # tumour centre: n . c = 17.9 - 1 > offset + radius
    result = resection_volumes(label, plane_patch(offset * normal, -normal, 90.0, 61, spin=0.4))
    cap = ellipsoid_cap_ml(SEMI_AXES, normal, offset)
    assert abs(result.resected_ml - cap) / cap < 0.01
    liver = sitk.GetArrayFromImage(label) >= 1
    assert result.resected_voxels + result.remnant_voxels == result.total_voxels == int(liver.sum())
    on_tumour_side = liver & (voxel_centres(label) @ normal > offset)
    assert np.array_equal(mask_array(result.resected_mask), on_tumour_side)


def test_sphere_cap_around_tumour_gives_the_lens_volume():
    liver_radius, cap_centre, cap_radius = 50.0, np.array([40.0, 0.0, 0.0]), 20.0
    case = phantom.ellipsoid_case((liver_radius,) * 3, tumours=(((38.0, 0.0, 0.0), 6.0),), vessels=False)
    # The cap sphere leaves the liver at 108 degrees from -x; 125 degrees reaches beyond it.
    surface = sphere_cap(cap_centre, cap_radius, (-1, 0, 0), np.radians(125.0))
    result = resection_volumes(case.labelmap(), surface)
    d, big, small = cap_centre[0], liver_radius, cap_radius
    lens_mm3 = (
        np.pi
        * (big + small - d) ** 2
        * (d**2 + 2 * d * small - 3 * small**2 + 2 * d * big + 6 * small * big - 3 * big**2)
        / (12 * d)
    )
    assert abs(result.resected_ml - lens_mm3 / 1000.0) / (lens_mm3 / 1000.0) < 0.01
    assert result.resected_voxels + result.remnant_voxels == result.total_voxels


def _random_grid(spacing, angles, size=(18, 16, 14)) -> sitk.Image:
    image = sitk.Image(list(size), sitk.sitkUInt8)
    image.SetSpacing(tuple(float(s) for s in spacing))
    image.SetDirection(sitk.Euler3DTransform((0, 0, 0), *angles).GetMatrix())
    image.SetOrigin((3.0, -7.0, 11.0))
    return image


def _gaps(barrier: np.ndarray, side: np.ndarray) -> int:
    """Face-neighbour pairs on strictly opposite sides with no barrier voxel among them."""
    count = 0
    for axis in range(3):
        first = [slice(None)] * 3
        second = [slice(None)] * 3
        first[axis], second[axis] = slice(0, -1), slice(1, None)
        opposite = side[tuple(first)] * side[tuple(second)] < 0
        count += int(np.sum(opposite & ~barrier[tuple(first)] & ~barrier[tuple(second)]))
    return count


unit = st.floats(-1.0, 1.0, allow_nan=False)
axis_aligned = st.sampled_from(
    [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 0.0), (0.0, 1.0, -1.0)]
)
normals = st.one_of(st.tuples(unit, unit, unit).filter(lambda n: np.linalg.norm(n) > 0.1), axis_aligned)
spacings = st.tuples(*(st.floats(0.4, 3.0) for _ in range(3)))
angles = st.tuples(*(st.floats(-np.pi, np.pi) for _ in range(3)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    normal=normals, spacing=spacings, rotation=angles, shift=st.floats(-1.5, 1.5), index_frame=st.booleans()
)
def test_plane_barrier_is_gap_free_and_growth_never_leaks(normal, spacing, rotation, shift, index_frame):
    image = _random_grid(spacing, rotation)
    centres = voxel_centres(image)
    middle = index_to_physical(image, [[8.0, 7.0, 6.0]])[0]
    normal = np.asarray(normal, dtype=np.float64)
    if index_frame:  # a plane aligned with (or diagonal to) the index axes, through voxel centres
        normal = np.array(image.GetDirection()).reshape(3, 3) @ (normal / np.array(spacing))
    normal /= np.linalg.norm(normal)
    point = middle + shift * min(spacing) * normal * (not index_frame)
    surface = plane_patch(point, normal, 4.0 * max(spacing) * 20, 7)
    side = (centres - point) @ normal
    side[np.abs(side) < 1e-9 * max(spacing)] = 0.0
    barrier = mask_array(barrier_mask(surface, image))
    assert _gaps(barrier, np.sign(side)) == 0
    # Growth on a box-shaped liver from the voxel deepest on the negative side.
    image_array = np.ones(image.GetSize()[::-1], np.uint8)
    label = sitk.GetImageFromArray(image_array)
    label.CopyInformation(image)
    seed = centres.reshape(-1, 3)[np.argmin(side)]
    result = resection_volumes(label, surface, seeds=[seed])
    resected = mask_array(result.resected_mask)
    assert not np.any(resected & (side > 0))
    assert np.all(resected[side < 0])
    assert result.resected_voxels + result.remnant_voxels == result.total_voxels == image_array.size


@settings(max_examples=25, deadline=None)
@given(spacing=spacings, rotation=angles, radius=st.floats(2.0, 9.0), resolution=st.integers(6, 24))
def test_closed_mesh_barrier_is_gap_free(spacing, rotation, radius, resolution):
    """A coarse polyhedron at any grid: the side of each voxel centre comes from VTK's
    signed distance to the same polyhedron (an independent implementation)."""
    image = _random_grid(spacing, rotation, size=(14, 13, 12))
    centres = voxel_centres(image)
    middle = index_to_physical(image, [[6.3, 6.1, 5.7]])[0]
    scale = radius * min(spacing)
    sphere = phantom.sphere_mesh(middle, scale, resolution=resolution)
    side = signed_distances(centres.reshape(-1, 3), sphere).reshape(centres.shape[:3])
    side[np.abs(side) < 1e-9 * scale] = 0.0
    barrier = mask_array(barrier_mask(sphere, image))
    assert _gaps(barrier, np.sign(side)) == 0


def test_patch_that_does_not_reach_the_liver_boundary_leaks(ellipsoid_1mm):
    # The section of the liver at x = 4.37 reaches |y| = 44.9: a 2 x 40 mm wide patch leaves a gap.
    with pytest.raises(ResectionLeakError, match="does not cut through the parenchyma") as error:
        resection_volumes(ellipsoid_1mm, plane_patch((4.37, 0, 0), (-1, 0, 0), 40.0, 41))
    assert "edge lies inside the liver" in str(error.value)
    with pytest.raises(ResectionLeakError):
        resection_volumes(ellipsoid_1mm, plane_patch((4.37, 0, 0), (-1, 0, 0), 43.0, 41))


def test_a_small_gap_at_the_boundary_still_leaks():
    # A sphere cap that stops just short of the liver surface.
    case = phantom.ellipsoid_case((50.0,) * 3, tumours=(((38.0, 0.0, 0.0), 6.0),), vessels=False)
    with pytest.raises(ResectionLeakError):
        resection_volumes(case.labelmap(), sphere_cap((40.0, 0.0, 0.0), 20.0, (-1, 0, 0), np.radians(100.0)))


def test_edge_extension_closes_a_gap_at_the_liver_boundary(ellipsoid_1mm):
    # The section at x = 4.37 reaches |y| = 44.9 mm: a 2 x 43 mm patch misses it by 1.9 mm.
    short = plane_patch((4.37, 0, 0), (-1, 0, 0), 43.0, 41)
    with pytest.raises(ResectionLeakError):
        resection_volumes(ellipsoid_1mm, short)
    extended = resection_volumes(ellipsoid_1mm, short, edge_extension_mm=3.0)
    liver = sitk.GetArrayFromImage(ellipsoid_1mm) >= 1
    assert np.array_equal(
        mask_array(extended.resected_mask), liver & (voxel_centres(ellipsoid_1mm)[..., 0] > 4.37)
    )
    with pytest.raises(InputError, match="edge_extension_mm"):
        resection_volumes(ellipsoid_1mm, short, edge_extension_mm=-1.0)


def test_fitted_bezier_patch_cuts_through_with_a_small_edge_extension():
    """The pipeline's surface: spherical contour, EFA, filling conformed to the sphere,
    Bezier fit. Its edge lies on the liver surface only up to the fit (tenths of a mm), so
    the bare patch leaks at 1 mm voxels; 1 mm of extension closes it, and the result is
    the liver inside the extraction sphere (the patch approximates that sphere)."""
    from liverplan import contour, efa, filling, surface

    case = phantom.ellipsoid_case(vessels=False)
    tumour_centre = np.asarray(case.truth["tumour_centres_mm"][0])
    _, external = contour.initial_reference_points(case.liver, case.tumours)
    internal = tumour_centre + 0.9 * (case.truth["center_mm"] - tumour_centre)
    loop = contour.spherical_contour(case.liver, internal, external, mode="cut")
    smooth = efa.fit(loop.points, power=0.9999).resample(100)
    sphere = filling.Sphere(tuple(loop.sphere_center), float(loop.sphere_radius_mm))
    grid = filling.fill_contour(smooth, shape=(50, 50), conform=sphere)
    mesh = surface.fit_bezier(grid).orient_towards(tumour_centre).mesh(resolution=(200, 200))
    label = case.labelmap()
    with pytest.raises(ResectionLeakError):
        resection_volumes(label, mesh)
    one, two = (resection_volumes(label, mesh, edge_extension_mm=e) for e in (1.0, 2.0))
    assert one.resected_voxels == two.resected_voxels
    liver = sitk.GetArrayFromImage(label) >= 1
    in_sphere = liver & (
        np.linalg.norm(voxel_centres(label) - loop.sphere_center, axis=-1) < loop.sphere_radius_mm
    )
    assert abs(one.resected_voxels / in_sphere.sum() - 1) < 0.001


def test_surface_that_misses_the_liver_is_refused(ellipsoid_1mm):
    with pytest.raises(ResectionLeakError, match="does not pass through the liver"):
        resection_volumes(ellipsoid_1mm, plane_patch((0, 0, 42.0), (0, 0, 1), 100.0, 11))


def test_surface_through_the_tumour_is_flagged(ellipsoid_1mm):
    cut_x = 31.3  # through the tumour (centre x = 25, radius 10); its centre is on the -x side
    result = resection_volumes(ellipsoid_1mm, plane_patch((cut_x, 0, 0), (1, 0, 0), 90.0, 31))
    assert result.cuts_tumour
    assert result.warnings[0].startswith("the resection surface passes through tumour 1")
    array = sitk.GetArrayFromImage(ellipsoid_1mm)
    across = (array == 2) & (voxel_centres(ellipsoid_1mm)[..., 0] > cut_x)
    voxel_ml = np.prod(ellipsoid_1mm.GetSpacing()) / 1000.0
    assert result.tumour_in_remnant_ml == pytest.approx(across.sum() * voxel_ml)
    assert np.array_equal(
        mask_array(result.resected_mask), (array >= 1) & (voxel_centres(ellipsoid_1mm)[..., 0] < cut_x)
    )
    valid = resection_volumes(ellipsoid_1mm, plane_patch((4.37, 0, 0), (-1, 0, 0), 80.0, 41))
    assert not valid.cuts_tumour and valid.tumour_in_remnant_ml == 0.0


def test_surface_between_two_tumours_needs_a_choice():
    tumours = (TUMOUR, ((-30.0, 0.0, 0.0), 8.0))
    case = phantom.ellipsoid_case(SEMI_AXES, tumours=tumours, vessels=False)
    label = case.labelmap()
    surface = plane_patch((4.37, 0, 0), (-1, 0, 0), 80.0, 41)
    with pytest.raises(InvalidPlanError, match="separates the tumours") as error:
        resection_volumes(label, surface)
    assert not isinstance(error.value, ResectionLeakError)
    chosen = resection_volumes(label, surface, seeds=[TUMOUR[0]])
    assert chosen.resected_voxels > 0
    assert any("in the remnant" in text for text in chosen.warnings)


def test_tumour_meshes_and_tumour_images_seed_the_growth():
    case = phantom.ellipsoid_case(SEMI_AXES, tumours=(TUMOUR,), vessels=False)
    parenchyma_only = sitk.Cast(case.labelmap() >= 1, sitk.sitkUInt8)
    surface = plane_patch((4.37, 0, 0), (-1, 0, 0), 80.0, 41)
    with pytest.raises(InputError, match="no tumour"):
        resection_volumes(parenchyma_only, surface)
    from_mesh = resection_volumes(parenchyma_only, surface, tumours=case.tumours)
    tumour_image = sitk.Cast(case.labelmap() == 2, sitk.sitkUInt8)
    from_image = resection_volumes(parenchyma_only, surface, tumours=tumour_image)
    reference = resection_volumes(case.labelmap(), surface)
    assert from_mesh.resected_voxels == from_image.resected_voxels == reference.resected_voxels
    assert from_image.tumour_ml == pytest.approx(reference.tumour_ml)
    assert from_mesh.tumour_ml == pytest.approx(reference.tumour_ml, rel=0.05)


def test_bad_inputs_are_refused_with_clear_errors(ellipsoid_1mm):
    surface = plane_patch((4.37, 0, 0), (-1, 0, 0), 80.0, 11)
    empty = sitk.Image(ellipsoid_1mm.GetSize(), sitk.sitkUInt8)
    empty.CopyInformation(ellipsoid_1mm)
    with pytest.raises(InputError, match="no parenchyma"):
        resection_volumes(empty, surface)
    with pytest.raises(InputError, match="outside the label image"):
        resection_volumes(ellipsoid_1mm, plane_patch((500.0, 0, 0), (1, 0, 0), 20.0, 5))
    with pytest.raises(InputError, match="outside the liver"):
        resection_volumes(ellipsoid_1mm, surface, seeds=[[0.0, 0.0, 41.5]])
    with pytest.raises(InputError, match="outside the label image"):
        resection_volumes(ellipsoid_1mm, surface, seeds=[[0.0, 0.0, 400.0]])
    with pytest.raises(InputError, match="lies on the resection surface"):
        resection_volumes(ellipsoid_1mm, surface, seeds=[[4.2, 0.0, 0.0]])
    other_grid = sitk.Image([10, 10, 10], sitk.sitkUInt8)
    with pytest.raises(InputError, match="not on the liver label image's grid"):
        resection_volumes(ellipsoid_1mm, surface, tumours=other_grid)
    with pytest.raises(InputError, match="vtkPolyData"):
        resection_volumes(ellipsoid_1mm, np.zeros((3, 3)))
    with pytest.raises(InputError, match="floating-point"):
        resection_volumes(sitk.Cast(ellipsoid_1mm, sitk.sitkFloat32), surface)


@pytest.mark.data
@pytest.mark.slow
def test_real_case_planar_cut_near_the_tumour(case_a):
    label = case_a.labelmap(1.0)
    # The tumour ends at x = -3.4 mm; cut at x = 2 mm, remnant towards +x.
    cut_x = 2.0
    result = resection_volumes(
        label, plane_patch((cut_x, -175.0, -303.0), (1, 0, 0), 160.0, 161), tumours=case_a.tumours
    )
    array = sitk.GetArrayFromImage(label)
    liver = array >= 1
    assert result.resected_voxels + result.remnant_voxels == result.total_voxels == int(liver.sum())
    assert 0.0 < result.remnant_percent < 100.0
    tumour = array >= 2
    assert np.all(mask_array(result.resected_mask)[tumour])
    assert result.tumour_ml == pytest.approx(tumour.sum() * np.prod(label.GetSpacing()) / 1000.0)
    # Oracle: the 6-connected pieces of the liver on the tumour side that hold tumour.
    pieces, _ = ndimage.label(liver & (voxel_centres(label)[..., 0] < cut_x))
    expected = np.isin(pieces, np.unique(pieces[tumour & (pieces > 0)]))
    assert np.array_equal(mask_array(result.resected_mask), expected)


@pytest.mark.data
@pytest.mark.slow
def test_the_case_labelmap_box_is_found_once_and_gives_the_same_voxels(case_a):
    # The label image case_labelmap shares keeps its liver box; oracle: the same call on
    # an unshared copy of the image (its box found by a scan of the whole array).
    from liverplan import labelmaps

    label = labelmaps.case_labelmap(case_a, 1.0)
    copy = sitk.Image(label)
    surface = plane_patch((2.0, -175.0, -303.0), (1, 0, 0), 160.0, 161)
    shared = resection_volumes(label, surface, tumours=case_a.tumours)
    assert labelmaps._shared_labels[id(label)][1][1] == labelmaps._liver_box(sitk.GetArrayViewFromImage(label), 1)
    again = resection_volumes(label, surface, tumours=case_a.tumours)
    alone = resection_volumes(copy, surface, tumours=case_a.tumours)
    assert id(copy) not in labelmaps._shared_labels
    for result in (again, alone):
        assert (result.resected_voxels, result.remnant_voxels, result.barrier_voxels) == (
            shared.resected_voxels, shared.remnant_voxels, shared.barrier_voxels
        )
        assert np.array_equal(mask_array(result.resected_mask), mask_array(shared.resected_mask))
        assert np.array_equal(mask_array(result.remnant_mask), mask_array(shared.remnant_mask))
    assert shared.volumes() == {
        "resected_ml": shared.resected_ml,
        "remnant_ml": shared.remnant_ml,
        "total_ml": shared.total_ml,
        "remnant_percent": shared.remnant_percent,
        "tumour_ml": shared.tumour_ml,
        "barrier_voxels": shared.barrier_voxels,
        "spacing_mm": [1.0, 1.0, 1.0],
    }
