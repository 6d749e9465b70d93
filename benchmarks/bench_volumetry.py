"""Volumetry and margins against their bare library baselines, measured in the same run.

* Volumetry on a 512 x 512 x 300 label image at 0.8 mm (an ellipsoid liver of about
  1.79 l with a 15 mm tumour) cut by an oblique 200 x 200 plane mesh, against a bare
  SimpleITK ConnectedThreshold from the tumour on the same image (target: at most 2x).
* Safety margins of a 200 x 200 surface against a 4k-triangle tumour (target: under
  30 ms), against vtkImplicitPolyDataDistance evaluating the same 40,000 points.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import SimpleITK as sitk
import vtk
from vtk.util import numpy_support

from liverplan import io, margins, phantom, volumetry
from liverplan.geometry import points_of, polydata_from_arrays

SIZE = (512, 512, 300)
SPACING = 0.8
SEMI_AXES = np.array([95.0, 75.0, 60.0])
TUMOUR_CENTRE = np.array([35.0, -10.0, 5.0])
TUMOUR_RADIUS = 15.0


def _label_image() -> sitk.Image:
    """The 0.8 mm benchmark liver, centred in the image; filled slice by slice (small memory)."""
    nx, ny, nz = SIZE
    centre = np.array(SIZE) * SPACING / 2.0
    x = np.arange(nx) * SPACING - centre[0]
    y = np.arange(ny) * SPACING - centre[1]
    array = np.zeros(SIZE[::-1], dtype=np.uint8)
    for k in range(nz):
        z = k * SPACING - centre[2]
        if abs(z) > SEMI_AXES[2]:
            continue
        liver = (x[None, :] / SEMI_AXES[0]) ** 2 + (y[:, None] / SEMI_AXES[1]) ** 2 + (
            z / SEMI_AXES[2]
        ) ** 2 <= 1
        tumour = (x[None, :] - TUMOUR_CENTRE[0]) ** 2 + (y[:, None] - TUMOUR_CENTRE[1]) ** 2 + (
            z - TUMOUR_CENTRE[2]
        ) ** 2 <= TUMOUR_RADIUS**2
        array[k] = np.where(tumour & liver, 2, liver.astype(np.uint8))
    image = sitk.GetImageFromArray(array)
    image.SetSpacing((SPACING,) * 3)
    image.SetOrigin(tuple(-centre))
    return image


def plane_patch(point, normal, half_mm: float, resolution: int) -> vtk.vtkPolyData:
    """A square triangulated patch (resolution x resolution points), wound along ``normal``."""
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    u = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    s = np.linspace(-half_mm, half_mm, resolution)
    grid = np.asarray(point) + s[:, None, None] * u + s[None, :, None] * v
    i, j = np.meshgrid(np.arange(resolution - 1), np.arange(resolution - 1), indexing="ij")
    a = (i * resolution + j).ravel()
    triangles = np.concatenate(
        [np.stack([a, a + 1, a + resolution + 1], 1), np.stack([a, a + resolution + 1, a + resolution], 1)]
    )
    return polydata_from_arrays(grid.reshape(-1, 3), triangles)


def stages():
    image = _label_image()
    seed_index = image.TransformPhysicalPointToIndex(tuple(TUMOUR_CENTRE))
    # Oblique plane 8 mm from the tumour's surface, normal towards the remnant.
    normal = np.array([-1.0, 0.25, 0.15])
    normal /= np.linalg.norm(normal)
    plane_point = TUMOUR_CENTRE + (TUMOUR_RADIUS + 8.0) * normal
    surface = plane_patch(plane_point, normal, 130.0, 200)

    def bare_connected_threshold():
        return sitk.ConnectedThreshold(image, seedList=[seed_index], lower=1, upper=2)

    def resection_volumes():
        return volumetry.resection_volumes(image, surface)

    # Margins: 200 x 200 surface, tumour of 4,092 triangles (66 meridians x 33 parallels).
    tumour = phantom.sphere_mesh(TUMOUR_CENTRE, TUMOUR_RADIUS, resolution=66)
    near_surface = plane_patch(TUMOUR_CENTRE + (TUMOUR_RADIUS + 5.0) * normal, normal, 100.0, 200)
    distance = vtk.vtkImplicitPolyDataDistance()
    distance.SetInput(tumour)
    query = numpy_support.numpy_to_vtk(points_of(near_surface), deep=True)

    def implicit_distance():
        values = vtk.vtkDoubleArray()
        distance.FunctionValue(query, values)
        return values

    def safety_margins():
        return margins.safety_margins(near_surface, [tumour], threshold_mm=10.0)

    def margin_map():
        return margins.margin_map(near_surface, [tumour])

    triangles = tumour.GetNumberOfPolys()
    result = [
        ("volumetry: bare sitk.ConnectedThreshold 512x512x300", bare_connected_threshold),
        ("volumetry: resection_volumes 512x512x300, 200x200 plane", resection_volumes),
        (f"margins: vtkImplicitPolyDataDistance 40k points vs {triangles} triangles", implicit_distance),
        (f"margins: safety_margins 200x200 vs {triangles} triangles", safety_margins),
        (f"margins: margin_map 200x200 vs {triangles} triangles", margin_map),
    ]
    case_dir = _case_dir()
    if case_dir is not None:
        case = io.read_case(case_dir)
        cut = plane_patch((2.0, -175.0, -303.0), (1.0, 0.0, 0.0), 160.0, 200)
        label = case.labelmap(1.0)
        result += [
            (
                "volumetry: resection_volumes liver-case-a 1 mm, 200x200 plane",
                lambda: volumetry.resection_volumes(label, cut, tumours=case.tumours),
            ),
            (
                "margins: safety_margins liver-case-a, 200x200 plane clipped to the liver",
                lambda: margins.safety_margins(cut, case.tumours, liver=case.liver),
            ),
            (
                "margins: vessel_contacts liver-case-a, 200x200 plane clipped to the liver",
                lambda: margins.vessel_contacts(cut, case.vessels, liver=case.liver),
            ),
        ]
    return result


def _case_dir() -> Path | None:
    folder = Path(os.environ.get("LIVERPLAN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    case_dir = folder / "liver-case-a"
    return case_dir if (case_dir / "liver.vtk").is_file() else None
