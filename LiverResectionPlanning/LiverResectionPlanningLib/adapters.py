"""MRML nodes <-> liverplan objects.

This is the only place where the frame changes: Slicer's world is RAS, liverplan's world
is LPS (SimpleITK's physical space, DESIGN.md "Frames and units"). Every function here takes
or returns LPS on the liverplan side and RAS on the MRML side, and converts with
:func:`liverplan.kernels.geometry.ras_to_lps` / :func:`liverplan.kernels.geometry.lps_to_ras` only.

Parent transforms: reading a node under a transform applies the transform to a copy of the
data (the node itself is left as it is, so the user's scene is never modified); a
non-linear transform above an image is refused, since honouring it would need resampling.
Output nodes must not be under a transform (the planned geometry is already in world
coordinates); writing to one raises :class:`liverplan.InputError`.

No qt here: these functions run in Slicer and in plain Python with the slicer-core wheel.
"""

from __future__ import annotations

import numpy as np
import SimpleITK as sitk
import slicer
import vtk
from vtk.util import numpy_support

from liverplan.cases.case import FIRST_TUMOUR_VALUE, LIVER_VALUE
from liverplan.errors import InputError
from liverplan.kernels.geometry import index_to_physical_matrix, lps_to_ras, points_of, ras_to_lps

__all__ = [
    "RAS_LPS_4X4",
    "ensure_scene_support",
    "polydata_from_model_node",
    "ras_polydata",
    "set_model_polydata",
    "polydata_from_segment",
    "segment_ids",
    "labelmap_from_segments",
    "image_from_volume_node",
    "update_volume_node_from_image",
    "oriented_image_from_mask",
    "points_from_markups",
    "set_markups_points",
    "line_endpoints",
    "control_net_from_markups",
    "set_control_net",
    "camera_view_lps",
    "fill_table",
    "table_rows",
    "check_untransformed",
    "save_scene",
]

#: The 4x4 change of frame between RAS and LPS (its own inverse).
RAS_LPS_4X4 = np.diag([-1.0, -1.0, 1.0, 1.0])

# Storage node classes MRML needs to save and reload what the scene logic makes; Slicer
# registers them at start-up, a bare vtkMRMLScene (the slicer-core wheel) does not.
_STORAGE_CLASSES = (
    "vtkMRMLMarkupsJsonStorageNode",
    "vtkMRMLTextStorageNode",
    "vtkMRMLSegmentationStorageNode",
)


def ensure_scene_support(scene) -> None:
    """Register the node classes and segmentation conversion rules the planning needs.

    Idempotent; in the Slicer application everything is already registered and this does
    nothing.
    """
    for class_name in _STORAGE_CLASSES:
        if not scene.IsNodeClassRegistered(class_name):
            scene.RegisterNodeClass(getattr(slicer, class_name)())
    factory = slicer.vtkSegmentationConverterFactory.GetInstance()
    names = {rule.GetName() for rule in factory.GetConverterRules()}
    for rule_class in (
        slicer.vtkBinaryLabelmapToClosedSurfaceConversionRule,
        slicer.vtkClosedSurfaceToBinaryLabelmapConversionRule,
    ):
        rule = rule_class()
        if rule.GetName() not in names:
            factory.RegisterConverterRule(rule)


def _node_name(node) -> str:
    return f"'{node.GetName()}'" if node is not None else "(none)"


def check_untransformed(node) -> None:
    """Refuse an output node that sits under a parent transform."""
    parent = node.GetParentTransformNode()
    if parent is not None:
        raise InputError(
            f"the output node {_node_name(node)} is under the transform {_node_name(parent)}: "
            "move it out of the transform (Data module) so the plan is shown where it was computed"
        )


def _to_world_matrix(node, *, what: str) -> np.ndarray:
    """The 4x4 linear node-to-world matrix (RAS); refuses a non-linear parent transform."""
    parent = node.GetParentTransformNode()
    if parent is None:
        return np.eye(4)
    if not parent.IsTransformToWorldLinear():
        raise InputError(
            f"{what} {_node_name(node)} is under the non-linear transform {_node_name(parent)}: "
            "harden the transform on the node first (Data module: right-click, Harden transform)"
        )
    matrix = vtk.vtkMatrix4x4()
    parent.GetMatrixTransformToWorld(matrix)
    return _array_from_vtk_matrix(matrix)


def _array_from_vtk_matrix(matrix: vtk.vtkMatrix4x4) -> np.ndarray:
    return np.array([[matrix.GetElement(i, j) for j in range(4)] for i in range(4)])


def _vtk_matrix(array: np.ndarray) -> vtk.vtkMatrix4x4:
    matrix = vtk.vtkMatrix4x4()
    for i in range(4):
        for j in range(4):
            matrix.SetElement(i, j, float(array[i, j]))
    return matrix


def _flip_polydata(polydata: vtk.vtkPolyData, convert) -> vtk.vtkPolyData:
    """Copy of a mesh with points, normals and vectors converted by ``convert`` (RAS <-> LPS).

    The change of frame negates x and y: a rotation (determinant +1), so the triangles keep
    their orientation and only coordinates and vector arrays change.
    """
    output = vtk.vtkPolyData()
    output.DeepCopy(polydata)
    if output.GetNumberOfPoints() == 0:
        return output
    output.GetPoints().SetData(numpy_support.numpy_to_vtk(convert(points_of(polydata)), deep=True))
    point_data = output.GetPointData()
    vector_arrays = {id(a): a for a in (point_data.GetNormals(), point_data.GetVectors()) if a is not None}
    for array in vector_arrays.values():
        view = numpy_support.vtk_to_numpy(array)  # a view on the copy's memory
        view[:] = convert(view.astype(np.float64))
        array.Modified()
    return output


def _transformed(polydata: vtk.vtkPolyData, node) -> vtk.vtkPolyData:
    """The mesh of a node in world RAS: its parent transform applied to a copy."""
    parent = node.GetParentTransformNode()
    if parent is None:
        return polydata
    transform = vtk.vtkGeneralTransform()
    parent.GetTransformToWorld(transform)
    apply = vtk.vtkTransformPolyDataFilter()
    apply.SetInputData(polydata)
    apply.SetTransform(transform)
    apply.Update()
    output = vtk.vtkPolyData()
    output.DeepCopy(apply.GetOutput())
    return output


def polydata_from_model_node(node) -> vtk.vtkPolyData:
    """The mesh of a model node in world LPS (a copy; parent transform applied).

    Raises
    ------
    InputError
        When the node is missing or holds no mesh.
    """
    if node is None:
        raise InputError("no model selected: choose the liver / tumour model first")
    polydata = node.GetPolyData()
    if polydata is None or polydata.GetNumberOfPoints() == 0:
        raise InputError(f"the model {_node_name(node)} is empty: load or create its surface first")
    return _flip_polydata(_transformed(polydata, node), ras_to_lps)


def ras_polydata(polydata_lps: vtk.vtkPolyData) -> vtk.vtkPolyData:
    """A copy of an LPS mesh in RAS (e.g. for a closed-surface segment)."""
    return _flip_polydata(polydata_lps, lps_to_ras)


def set_model_polydata(node, polydata_lps: vtk.vtkPolyData) -> None:
    """Show an LPS mesh in a model node (converted to RAS; arrays and normals kept)."""
    check_untransformed(node)
    node.SetAndObservePolyData(ras_polydata(polydata_lps))


def segment_ids(segmentation_node, names_or_ids=None) -> list[str]:
    """Segment IDs of a segmentation node, optionally selected by ID or name (in order)."""
    segmentation = segmentation_node.GetSegmentation()
    all_ids = [segmentation.GetNthSegmentID(i) for i in range(segmentation.GetNumberOfSegments())]
    if names_or_ids is None:
        return all_ids
    result = []
    for key in names_or_ids:
        if key in all_ids:
            result.append(key)
            continue
        by_name = segmentation.GetSegmentIdBySegmentName(key)
        if not by_name:
            raise InputError(f"the segmentation {_node_name(segmentation_node)} has no segment {key!r}")
        result.append(by_name)
    return result


def polydata_from_segment(segmentation_node, segment_id: str) -> vtk.vtkPolyData:
    """Closed surface of one segment in world LPS (Slicer's own closed-surface conversion,
    the surface the user sees in the 3D view)."""
    ensure_scene_support(segmentation_node.GetScene())
    segment_ids(segmentation_node, [segment_id])
    if not segmentation_node.CreateClosedSurfaceRepresentation():
        raise InputError(
            f"the segmentation {_node_name(segmentation_node)} cannot be converted to a closed surface"
        )
    polydata = vtk.vtkPolyData()
    segmentation_node.GetClosedSurfaceRepresentation(segment_id, polydata)
    if polydata.GetNumberOfPoints() == 0:
        name = segmentation_node.GetSegmentation().GetSegment(segment_id).GetName()
        raise InputError(f"the segment '{name}' is empty: paint it in the Segment Editor first")
    return _flip_polydata(_transformed(polydata, segmentation_node), ras_to_lps)


def _ijk_to_lps(ijk_to_ras: np.ndarray) -> np.ndarray:
    return RAS_LPS_4X4 @ ijk_to_ras


def _image_from_array(array_zyx: np.ndarray, ijk_to_lps: np.ndarray) -> sitk.Image:
    """A SimpleITK image from a voxel array and its IJK -> LPS affine (spacing, direction)."""
    linear = ijk_to_lps[:3, :3]
    spacing = np.linalg.norm(linear, axis=0)
    if np.any(spacing <= 0):
        raise InputError("the image has a zero voxel size: fix its geometry (Volumes module)")
    direction = linear / spacing
    if not np.allclose(direction.T @ direction, np.eye(3), atol=1e-4):
        raise InputError("the image's axes are sheared: resample it to an orthogonal grid first")
    image = sitk.GetImageFromArray(np.ascontiguousarray(array_zyx))
    image.SetSpacing(tuple(float(s) for s in spacing))
    image.SetDirection(tuple(float(d) for d in direction.ravel()))
    image.SetOrigin(tuple(float(o) for o in ijk_to_lps[:3, 3]))
    return image


def _array_of(image_data: vtk.vtkImageData) -> tuple[np.ndarray, np.ndarray]:
    """The voxels of a vtkImageData as (nz, ny, nx) and the index offset of its extent."""
    extent = image_data.GetExtent()
    dims = [extent[1] - extent[0] + 1, extent[3] - extent[2] + 1, extent[5] - extent[4] + 1]
    scalars = image_data.GetPointData().GetScalars()
    if scalars is None or min(dims) <= 0:
        raise InputError("the image holds no voxels")
    if scalars.GetNumberOfComponents() != 1:
        raise InputError("the image has several components per voxel: use a scalar or labelmap volume")
    array = numpy_support.vtk_to_numpy(scalars).reshape(dims[2], dims[1], dims[0]).copy()
    return array, np.array([extent[0], extent[2], extent[4]], dtype=np.float64)


def _with_index_offset(ijk_to_ras: np.ndarray, offset: np.ndarray) -> np.ndarray:
    shifted = ijk_to_ras.copy()
    shifted[:3, 3] += ijk_to_ras[:3, :3] @ offset
    return shifted


def image_from_volume_node(node) -> sitk.Image:
    """A scalar or labelmap volume node as a SimpleITK image (LPS physical space).

    The geometry comes from the node's IJK-to-RAS matrix (and a linear parent transform),
    so origin, spacing and oblique directions are exact; the voxel values are copied.
    """
    if node is None or node.GetImageData() is None:
        raise InputError("no volume selected, or the volume holds no image")
    matrix = vtk.vtkMatrix4x4()
    node.GetIJKToRASMatrix(matrix)
    array, offset = _array_of(node.GetImageData())
    ijk_to_ras = _to_world_matrix(node, what="the volume") @ _with_index_offset(
        _array_from_vtk_matrix(matrix), offset
    )
    return _image_from_array(array, _ijk_to_lps(ijk_to_ras))


def _image_data_from(image: sitk.Image, target: vtk.vtkImageData) -> None:
    array = sitk.GetArrayFromImage(image)
    nz, ny, nx = array.shape
    target.SetOrigin(0.0, 0.0, 0.0)
    target.SetSpacing(1.0, 1.0, 1.0)
    target.SetExtent(0, nx - 1, 0, ny - 1, 0, nz - 1)
    scalars = numpy_support.numpy_to_vtk(np.ascontiguousarray(array).ravel(), deep=True)
    target.GetPointData().SetScalars(scalars)


def _ijk_to_ras_of(image: sitk.Image) -> np.ndarray:
    return RAS_LPS_4X4 @ index_to_physical_matrix(image)


def update_volume_node_from_image(node, image: sitk.Image) -> None:
    """Put a SimpleITK image (LPS) into a scalar or labelmap volume node (RAS)."""
    check_untransformed(node)
    image_data = vtk.vtkImageData()
    _image_data_from(image, image_data)
    node.SetIJKToRASMatrix(_vtk_matrix(_ijk_to_ras_of(image)))
    node.SetAndObserveImageData(image_data)


def oriented_image_from_mask(mask: sitk.Image):
    """A binary SimpleITK mask (LPS) as a vtkOrientedImageData (RAS), e.g. for a segment."""
    oriented = slicer.vtkOrientedImageData()
    _image_data_from(sitk.Cast(mask > 0, sitk.sitkUInt8), oriented)
    oriented.SetImageToWorldMatrix(_vtk_matrix(_ijk_to_ras_of(mask)))
    return oriented


def _segment_labelmap(segmentation_node, segment_id: str) -> sitk.Image:
    oriented = slicer.vtkOrientedImageData()
    if not segmentation_node.GetBinaryLabelmapRepresentation(segment_id, oriented):
        raise InputError(f"the segment {segment_id!r} has no labelmap")
    matrix = vtk.vtkMatrix4x4()
    oriented.GetImageToWorldMatrix(matrix)
    array, offset = _array_of(oriented)
    ijk_to_ras = _to_world_matrix(segmentation_node, what="the segmentation") @ _with_index_offset(
        _array_from_vtk_matrix(matrix), offset
    )
    return _image_from_array((array > 0).astype(np.uint8), _ijk_to_lps(ijk_to_ras))


def labelmap_from_segments(segmentation_node, liver_segment_id: str, tumour_segment_ids=()) -> sitk.Image:
    """The liverplan label image of a segmentation: 0 background, 1 parenchyma, 2 + i tumour i.

    All segments are resampled (nearest neighbour) onto the liver segment's grid; tumours
    are written over the parenchyma, so the total liver is the union of the segments
    whether or not the liver segment already contains the tumours.
    """
    ensure_scene_support(segmentation_node.GetScene())
    segment_ids(segmentation_node, [liver_segment_id, *tumour_segment_ids])
    if not segmentation_node.CreateBinaryLabelmapRepresentation():
        raise InputError(
            f"the segmentation {_node_name(segmentation_node)} cannot be converted to a labelmap"
        )
    liver = _segment_labelmap(segmentation_node, liver_segment_id)
    label = sitk.GetArrayFromImage(liver) * np.uint8(LIVER_VALUE)
    for index, segment_id in enumerate(tumour_segment_ids):
        tumour = sitk.Resample(
            _segment_labelmap(segmentation_node, segment_id),
            liver,
            sitk.Transform(),
            sitk.sitkNearestNeighbor,
            0,
        )
        label[sitk.GetArrayViewFromImage(tumour) > 0] = FIRST_TUMOUR_VALUE + index
    result = sitk.GetImageFromArray(label)
    result.CopyInformation(liver)
    return result


def points_from_markups(node) -> np.ndarray:
    """World positions of a markups node's control points, (n, 3) LPS in mm."""
    if node is None:
        raise InputError("no markups selected")
    points = vtk.vtkPoints()
    node.GetControlPointPositionsWorld(points)
    if points.GetNumberOfPoints() == 0:
        return np.zeros((0, 3))
    return ras_to_lps(numpy_support.vtk_to_numpy(points.GetData()).astype(np.float64))


def set_markups_points(node, points_lps, labels=None) -> None:
    """Replace a markups node's control points with (n, 3) LPS points (shown in RAS).

    Existing points are moved in place when the count matches (their IDs, selection and
    lock states are kept), which is what an edit of an existing net needs.
    """
    check_untransformed(node)
    ras = lps_to_ras(points_lps) if len(np.asarray(points_lps)) else np.zeros((0, 3))
    was_modifying = node.StartModify()
    try:
        if node.GetNumberOfControlPoints() != len(ras):
            node.SetFixedNumberOfControlPoints(False)  # a fixed count blocks removing points
            node.RemoveAllControlPoints()
            for point in ras:
                node.AddControlPoint(vtk.vtkVector3d(*point))
        else:
            for index, point in enumerate(ras):
                node.SetNthControlPointPositionWorld(index, *point)
        if labels is not None:
            for index, label in enumerate(labels):
                node.SetNthControlPointLabel(index, str(label))
    finally:
        node.EndModify(was_modifying)


def line_endpoints(line_node) -> tuple[np.ndarray, np.ndarray]:
    """The reference points of a line node: (P_I, P_E) in LPS.

    Convention of the module: the line's first point is the internal point P_I, its second
    the external point P_E (METHOD.md 1a).
    """
    points = points_from_markups(line_node)
    if len(points) != 2:
        raise InputError(
            f"the reference line {_node_name(line_node)} has {len(points)} points: place both the "
            "internal (first) and the external (second) point"
        )
    return points[0], points[1]


def control_net_from_markups(node, shape) -> np.ndarray:
    """The control net held by a markups node, as a (rows, cols, 3) LPS array (row major)."""
    points = points_from_markups(node)
    rows, cols = (int(n) for n in shape)
    if len(points) != rows * cols:
        raise InputError(
            f"the control net {_node_name(node)} has {len(points)} points, the surface needs "
            f"{rows} x {cols}: do not add or delete control-net points, only move them"
        )
    return points.reshape(rows, cols, 3)


def set_control_net(node, control_points) -> None:
    """Show a (rows, cols, 3) LPS control net as labelled points ``P<i>,<j>`` (row major)."""
    net = np.asarray(control_points, dtype=np.float64)
    if net.ndim != 3 or net.shape[2] != 3:
        raise InputError(f"a control net is a (rows, cols, 3) array, got shape {net.shape}")
    rows, cols = net.shape[:2]
    labels = [f"P{i},{j}" for i in range(rows) for j in range(cols)]
    set_markups_points(node, net.reshape(-1, 3), labels)
    node.SetFixedNumberOfControlPoints(True)


def camera_view_lps(camera_node) -> tuple[np.ndarray, np.ndarray]:
    """The 3D view's camera as (view_up, view_direction) unit vectors in LPS.

    ``view_direction`` points from the camera position to its focal point (METHOD.md 1a's
    V_d); both vectors are directions, so only the RAS -> LPS flip applies.
    """
    up = np.asarray(camera_node.GetViewUp(), dtype=np.float64)
    direction = np.asarray(camera_node.GetFocalPoint(), dtype=np.float64) - np.asarray(
        camera_node.GetPosition(), dtype=np.float64
    )
    norms = np.linalg.norm([up, direction], axis=1)
    if np.any(norms == 0):
        raise InputError("the 3D view's camera has no direction: reset the 3D view")
    up_lps, direction_lps = ras_to_lps(np.array([up / norms[0], direction / norms[1]]))
    return up_lps, direction_lps


def fill_table(table_node, rows) -> None:
    """Write (quantity, value, unit) rows to a table node: text, double, text columns."""
    quantity, value, unit = vtk.vtkStringArray(), vtk.vtkDoubleArray(), vtk.vtkStringArray()
    for array, name in ((quantity, "Quantity"), (value, "Value"), (unit, "Unit")):
        array.SetName(name)
    for name, number, units in rows:
        quantity.InsertNextValue(str(name))
        value.InsertNextValue(float(number))
        unit.InsertNextValue(str(units))
    table = vtk.vtkTable()
    for array in (quantity, value, unit):
        table.AddColumn(array)
    table_node.SetAndObserveTable(table)


def table_rows(table_node) -> dict[str, float]:
    """The rows of a table written by :func:`fill_table`, as {quantity: value}."""
    table = table_node.GetTable()
    quantity, value = table.GetColumnByName("Quantity"), table.GetColumnByName("Value")
    if quantity is None or value is None:
        raise InputError(f"the table {_node_name(table_node)} is not a planning results table")
    return {quantity.GetValue(i): value.GetValue(i) for i in range(table.GetNumberOfRows())}


def save_scene(scene, path) -> None:
    """Save a scene as an .mrml file with every node's data written beside it.

    What Slicer's "Save" does for a plain vtkMRMLScene: each storable node gets its
    default storage node and writes its file into the scene's folder; nodes without one
    (short texts, colour tables) are kept in the .mrml file itself.
    """
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ensure_scene_support(scene)
    scene.SetRootDirectory(str(path.parent))
    nodes = scene.GetNodesByClass("vtkMRMLStorableNode")
    for index in range(nodes.GetNumberOfItems()):
        node = nodes.GetItemAsObject(index)
        if node.GetStorageNode() is None:
            node.AddDefaultStorageNode()
        storage = node.GetStorageNode()
        if storage is None:
            continue
        name = "".join(c if c.isalnum() or c in "-_" else "_" for c in node.GetName())
        storage.SetFileName(
            str(path.parent / f"{name}_{node.GetID()}.{storage.GetDefaultWriteFileExtension()}")
        )
        if not storage.WriteData(node):
            raise InputError(f"could not write the data of '{node.GetName()}' to {path.parent}")
    scene.SetURL(str(path))
    if not scene.Commit():
        raise InputError(f"could not write the scene file {path}")
