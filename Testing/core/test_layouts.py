"""Case folders in each layout users have: the same phantom gives the same case and plan.

Each test writes one phantom (an ellipsoid liver, two spherical tumours of different size,
two straight vessels) in a layout and reads it back with ``read_case``: the roles, the
voxels and the tumours must be those of the phantom's own labelmap, and a plan with fixed
reference points the same numbers.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import SimpleITK as sitk
import vtk

from liverplan import InputError, geometry, io, layouts, phantom
from liverplan.cases.case import FIRST_TUMOUR_VALUE, LIVER_VALUE
from liverplan.planning.planner import plan_resection

TUMOURS = (((12.0, -5.0, 4.0), 7.0), ((-15.0, 6.0, -4.0), 5.0))
PI, PE = np.array([0.0, 22.0, 0.0]), np.array([0.0, -70.0, 0.0])  # one sphere holds both tumours


@pytest.fixture(scope="module")
def source():
    """The phantom and its masks (z, y, x) on the labelmap grid."""
    case = phantom.ellipsoid_case((40, 32, 28), TUMOURS, spacing_mm=1.5, resolution=128)
    label = case.liver_label
    array = sitk.GetArrayFromImage(label)
    vessels = {
        name: sitk.GetArrayFromImage(geometry.label_from_surface(mesh, label)) > 0 for name, mesh in case.vessels.items()
    }
    return case, array, vessels


def image_like(array, reference, dtype=np.uint8) -> sitk.Image:
    image = sitk.GetImageFromArray(np.asarray(array).astype(dtype))
    image.CopyInformation(reference)
    return image


def write(folder, name, array, reference, dtype=np.uint8):
    folder.mkdir(parents=True, exist_ok=True)
    return io.write_image(image_like(array, reference, dtype), folder / name)


def write_totalsegmentator(folder, case, array, vessels):
    write(folder, "liver.nii.gz", array > 0, case.liver_label)
    write(folder, "liver_tumor.nii.gz", array >= FIRST_TUMOUR_VALUE, case.liver_label)
    write(folder, "liver_vessels.nii.gz", vessels["portal"] | vessels["hepatic"], case.liver_label)
    write(folder, "spleen.nii.gz", np.zeros_like(array), case.liver_label)  # another organ: ignored


def write_msd_task03(folder, case, array, vessels):
    write(folder, "liver_7.nii.gz", np.minimum(array, 2), case.liver_label)


def write_lits(folder, case, array, vessels):
    write(folder, "segmentation-7.nii", np.minimum(array, 2), case.liver_label)
    write(folder, "volume-7.nii", np.where(array > 0, 60.0, -1000.0), case.liver_label, np.float32)


def write_msd_task08(folder, case, array, vessels):
    hepatic_vessel = np.where(array >= 2, 2, np.where(vessels["portal"] | vessels["hepatic"], 1, 0))
    write(folder, "hepaticvessel_007.nii.gz", hepatic_vessel, case.liver_label)
    write(folder, "liver.nii.gz", array > 0, case.liver_label)


def write_ircadb(folder, case, array, vessels):
    # 3D-IRCADb masks are 0/255, one file per structure and per tumour.
    write(folder, "liver.nrrd", 255 * (array > 0), case.liver_label)
    for index in range(len(TUMOURS)):
        write(folder, f"livertumor{index + 1:02d}.nrrd", 255 * (array == 2 + index), case.liver_label)
    write(folder, "portalvein.nrrd", 255 * vessels["portal"], case.liver_label)
    write(folder, "venoussystem.nrrd", 255 * vessels["hepatic"], case.liver_label)
    write(folder, "bone.nrrd", np.zeros_like(array), case.liver_label)


def write_slicer_seg(folder, case, array, vessels):
    labels = np.where(array >= 2, 2, array)
    labels[vessels["portal"] & (array == 0)] = 3
    labels[vessels["hepatic"] & (array == 0)] = 4
    labels[:2, :2, :2] = 5  # another organ, named: left out
    seg = image_like(labels, case.liver_label)
    names = (("Liver", 1), ("Tumor", 2), ("Portal vein", 3), ("Hepatic veins", 4), ("Gallbladder", 5))
    for index, (name, value) in enumerate(names):
        seg.SetMetaData(f"Segment{index}_Name", name)
        seg.SetMetaData(f"Segment{index}_LabelValue", str(value))
        seg.SetMetaData(f"Segment{index}_Layer", "0")
    folder.mkdir(parents=True)
    io.write_image(seg, folder / "Segmentation.seg.nrrd")


def write_label_image(folder, case, array, vessels):
    write(folder, "case01.nii.gz", array, case.liver_label)  # read with labels="liver=1,tumour=2-3"


LAYOUTS = {
    "totalsegmentator": (write_totalsegmentator, None, {"vessels"}),
    "msd-task03": (write_msd_task03, None, set()),
    "lits": (write_lits, None, set()),
    "msd-task08": (write_msd_task08, None, {"vessels"}),  # with a liver.nii.gz
    "3d-ircadb": (write_ircadb, None, {"portal", "hepatic"}),
    "slicer-seg": (write_slicer_seg, None, {"portal", "hepatic"}),
    "label-image": (write_label_image, "liver=1,tumour=2-3", set()),
}


@pytest.fixture(scope="module")
def reference_plan(source):
    case, _, _ = source
    return plan_resection(case, p_internal=PI, p_external=PE, mesh_resolution=(80, 80))


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_each_layout_gives_the_phantom_case_and_plan(tmp_path, source, reference_plan, layout):
    case, array, vessels = source
    writer, labels, vessel_roles = LAYOUTS[layout]
    folder = tmp_path / "case"
    writer(folder, case, array, vessels)
    manifest = layouts.infer_manifest(folder, labels=labels)
    assert manifest.layout == layout, manifest
    # Other organs and the CT are listed as ignored, with the reason.
    ignored = {"totalsegmentator": "spleen.nii.gz", "lits": "volume-7.nii", "3d-ircadb": "bone.nrrd"}
    if layout in ignored:
        assert any(note.startswith(ignored[layout]) for note in manifest.ignored), manifest.ignored
    read = layouts.read_case(folder, labels=labels)
    # Roles: the liver, two tumours (largest first), the layout's vessels.
    assert len(read.tumours) == 2
    assert set(read.vessels) == vessel_roles
    # Voxels: the phantom's labelmap exactly (liver 1, tumours 2 and 3 by decreasing volume).
    assert np.array_equal(sitk.GetArrayFromImage(read.labelmap()), array)
    assert read.liver_label.GetSpacing() == case.liver_label.GetSpacing()
    volumes = [geometry.enclosed_volume_mm3(t) / 1000 for t in read.tumours]
    for volume, truth in zip(volumes, case.truth["tumour_ml"], strict=True):
        assert volume == pytest.approx(truth, rel=0.12)
    assert geometry.enclosed_volume_mm3(read.liver) / 1000 == pytest.approx(case.truth["liver_ml"], rel=0.02)
    # Plan numbers: volumetry on the same voxels, margins to the same tumours.
    plan = plan_resection(read, p_internal=PI, p_external=PE, mesh_resolution=(80, 80))
    assert plan.volumes["resected_ml"] == pytest.approx(reference_plan.volumes["resected_ml"], rel=1e-9)
    assert plan.volumes["total_ml"] == reference_plan.volumes["total_ml"]
    for mine, theirs in zip(plan.margins, reference_plan.margins, strict=True):
        assert mine.min_mm == pytest.approx(theirs.min_mm, abs=0.3)
    # The manifest info prints, saved as case.json and read again, gives the same case.
    (folder / layouts.MANIFEST_FILE).write_text(manifest.to_json())
    again = layouts.read_case(folder)
    assert np.array_equal(sitk.GetArrayFromImage(again.labelmap()), array)
    assert set(again.vessels) == vessel_roles


def test_mesh_folder_gives_the_same_case_within_voxel_rounding(tmp_path, source, reference_plan):
    case, _, _ = source
    folder = tmp_path / "meshes"
    folder.mkdir()
    io.write_mesh(case.liver, folder / "liver.vtk")
    append = vtk.vtkAppendPolyData()
    for tumour in case.tumours[::-1]:  # the smaller first: numbering follows volume, not file order
        append.AddInputData(tumour)
    append.Update()
    both = append.GetOutput()
    io.write_mesh(both, folder / "tumours.vtk")  # one file, two closed components: two tumours
    io.write_mesh(case.vessels["portal"], folder / "portal_vein.stl")
    io.write_mesh(case.vessels["hepatic"], folder / "hepatic_veins.ply")
    read = layouts.read_case(folder)
    assert "named-files" in layouts.infer_manifest(folder).layout
    assert len(read.tumours) == 2 and set(read.vessels) == {"portal", "hepatic"}
    assert read.liver_label is None
    truth = case.truth["tumour_ml"]
    assert [geometry.enclosed_volume_mm3(t) / 1000 for t in read.tumours] == pytest.approx(truth, rel=0.02)
    plan = plan_resection(read, p_internal=PI, p_external=PE, mesh_resolution=(80, 80), spacing_mm=1.5)
    assert plan.volumes["resected_ml"] == pytest.approx(reference_plan.volumes["resected_ml"], rel=0.03)
    assert plan.volumes["total_ml"] == pytest.approx(reference_plan.volumes["total_ml"], rel=0.02)


def test_binary_tumour_mask_with_seven_blobs_is_seven_tumours(tmp_path):
    centres = [(-24, 0, 0), (-12, 10, 0), (0, -10, 6), (12, 10, -6), (24, 0, 0), (0, 12, 12), (0, 0, -14)]
    radii = [3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0]
    case = phantom.ellipsoid_case((45, 35, 30), tuple(zip(centres, radii)), spacing_mm=1.0, resolution=96, vessels=False)
    array = sitk.GetArrayFromImage(case.liver_label)
    write(tmp_path, "liver.nii.gz", array > 0, case.liver_label)
    write(tmp_path, "liver_tumor.nii.gz", array >= 2, case.liver_label)  # binary: one value, seven blobs
    read = layouts.read_case(tmp_path)
    assert len(read.tumours) == 7
    # Numbered by decreasing volume: the largest sphere first.
    centroids = np.array([geometry.centre_of_mass(t) for t in read.tumours])
    assert np.allclose(centroids, np.array(centres[::-1], float), atol=0.5)
    labelled = sitk.GetArrayFromImage(read.labelmap())
    for index in range(7):
        expected = array == FIRST_TUMOUR_VALUE + (6 - index)
        assert np.array_equal(labelled == FIRST_TUMOUR_VALUE + index, expected)


def test_dicom_seg_written_by_highdicom_reads_with_frame_and_spacing(tmp_path):
    hd = pytest.importorskip("highdicom")
    from pydicom.sr.codedict import codes

    from .test_phantom import OBLIQUE

    case = phantom.ellipsoid_case(
        (30, 24, 20), (((18.0, -124.0, 43.0), 6.0),), spacing_mm=(1.2, 1.5, 2.0), direction=OBLIQUE.ravel(),
        center_mm=(10, -120, 40), resolution=96, vessels=False,
    )
    label = case.liver_label
    source_images = ct_series(label)
    descriptions = [
        hd.seg.SegmentDescription(
            segment_number=number, segment_label=text, segmented_property_category=category,
            segmented_property_type=kind, algorithm_type=hd.seg.SegmentAlgorithmTypeValues.MANUAL,
        )
        for number, text, category, kind in (
            (1, "Liver", codes.SCT.Organ, codes.SCT.Liver),
            (2, "Lesion A", codes.SCT.MorphologicallyAbnormalStructure, codes.SCT.Neoplasm),
            (3, "Spleen", codes.SCT.Organ, codes.SCT.Spleen),
        )
    ]
    array = sitk.GetArrayFromImage(label)
    assert set(np.unique(array)) == {0, 1, 2}
    seg = hd.seg.Segmentation(
        source_images=source_images, pixel_array=array, segmentation_type=hd.seg.SegmentationTypeValues.BINARY,
        segment_descriptions=descriptions, series_instance_uid=hd.UID(), series_number=2, sop_instance_uid=hd.UID(),
        instance_number=1, manufacturer="liverplan tests", manufacturer_model_name="phantom", software_versions="1",
        device_serial_number="1",
    )
    folder = tmp_path / "dicom"
    folder.mkdir()
    seg.save_as(folder / "seg.dcm")
    manifest = layouts.infer_manifest(folder)
    assert manifest.layout == "dicom-seg"
    assert manifest.files[0].labels == {"liver": (1,), "tumour": (2,)}  # the spleen is no liver structure
    read = layouts.read_case(folder)
    back = read.liver_label
    assert np.allclose(back.GetSpacing(), label.GetSpacing(), atol=1e-6)
    assert np.allclose(back.GetDirection(), label.GetDirection(), atol=1e-6)
    # The SEG stores the non-empty frames only: its grid is a block of the source grid.
    offset = np.array(label.TransformPhysicalPointToContinuousIndex(back.GetOrigin()))
    assert np.allclose(offset, np.round(offset), atol=1e-4) and np.allclose(offset[:2], 0, atol=1e-4)
    on_source = sitk.Resample(back, label, sitk.Transform(), sitk.sitkNearestNeighbor, 0)
    assert np.array_equal(sitk.GetArrayFromImage(on_source), array)
    assert len(read.tumours) == 1
    assert np.allclose(geometry.centre_of_mass(read.tumours[0]), case.truth["tumour_centres_mm"][0], atol=0.5)
    # Given as the command line's --liver file, the SEG is read the same way.
    alone = layouts.read_case_files(liver=folder / "seg.dcm")
    assert np.array_equal(sitk.GetArrayFromImage(alone.labelmap()), sitk.GetArrayFromImage(read.labelmap()))


def ct_series(image: sitk.Image) -> list:
    """Single-frame CT datasets on the grid of ``image`` (zero pixels): the SEG's source images."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    direction = np.array(image.GetDirection()).reshape(3, 3)
    spacing, origin, size = np.array(image.GetSpacing()), np.array(image.GetOrigin()), image.GetSize()
    study, series, frame = generate_uid(), generate_uid(), generate_uid()
    datasets = []
    for k in range(size[2]):
        ds = Dataset()
        ds.file_meta = FileMetaDataset()
        ds.file_meta.MediaStorageSOPClassUID = CTImageStorage
        ds.file_meta.MediaStorageSOPInstanceUID = uid = generate_uid()
        ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, uid
        ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame
        ds.PatientName, ds.PatientID, ds.PatientBirthDate, ds.PatientSex = "Phantom^Liver", "P1", "", "O"
        ds.StudyDate, ds.StudyTime, ds.StudyID, ds.AccessionNumber = "20260101", "120000", "1", ""
        ds.ReferringPhysicianName, ds.Modality, ds.Manufacturer = "", "CT", "liverplan tests"
        ds.SeriesNumber, ds.InstanceNumber = 1, k + 1
        ds.ImagePositionPatient = [float(x) for x in origin + direction[:, 2] * spacing[2] * k]
        ds.ImageOrientationPatient = [float(x) for x in np.concatenate([direction[:, 0], direction[:, 1]])]
        ds.PixelSpacing = [float(spacing[1]), float(spacing[0])]
        ds.SliceThickness = float(spacing[2])
        ds.Rows, ds.Columns = size[1], size[0]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.RescaleIntercept, ds.RescaleSlope = 0, 1
        ds.PixelData = np.zeros((size[1], size[0]), np.int16).tobytes()
        datasets.append(ds)
    return datasets


# ----------------------------------------------------------------------------- ambiguity


def test_ambiguous_folders_are_refused_with_the_candidates_and_a_manifest_resolves_them(tmp_path, source):
    case, array, _ = source
    two = tmp_path / "two-livers"
    write(two, "liver.nii.gz", array > 0, case.liver_label)
    write(two, "liver_corrected.nrrd", array > 0, case.liver_label)
    with pytest.raises(InputError) as error:
        layouts.read_case(two)
    message = str(error.value)
    assert "two liver files" in message and "liver.nii.gz" in message and "liver_corrected.nrrd" in message
    assert "case.json" in message and '"role"' in message
    manifest = {"files": [{"path": "liver_corrected.nrrd", "role": "liver"}]}
    (two / "case.json").write_text(json.dumps(manifest))
    assert layouts.read_case(two).sources["liver_label"].endswith("liver_corrected.nrrd")

    double = tmp_path / "double-role"
    write(double, "liver.nii.gz", array > 0, case.liver_label)
    write(double, "tumour_portal.nii.gz", array >= 2, case.liver_label)
    with pytest.raises(InputError, match=r"tumour_portal.nii.gz: its name matches tumour and portal"):
        layouts.read_case(double)

    unknown = tmp_path / "unknown-value"
    write(unknown, "labels.nii.gz", np.where(array == 3, 5, array), case.liver_label)
    with pytest.raises(InputError, match=r"label value\(s\) 5 \(\d+ voxels\) have no role"):
        layouts.read_case(unknown, labels="liver=1,tumour=2")
    assert len(layouts.read_case(unknown, labels="liver=1,tumour=2,tumour=5").tumours) == 2

    several = tmp_path / "liver-with-values"
    write(several, "liver.nii.gz", array, case.liver_label)
    with pytest.raises(InputError, match="several label values"):
        layouts.read_case(several)
    (several / "case.json").write_text(json.dumps(
        {"files": [{"path": "liver.nii.gz", "role": "labels", "labels": {"liver": [1], "tumour": [2, 3]}}]}
    ))
    assert np.array_equal(sitk.GetArrayFromImage(layouts.read_case(several).labelmap()), array)


def test_liver_mesh_and_liver_label_must_agree(tmp_path, source):
    case, array, _ = source
    folder = tmp_path / "case"
    folder.mkdir()
    io.write_mesh(case.liver, folder / "liver.vtk")
    io.write_mesh(case.tumours[0], folder / "tumour.vtk")
    # A 0/255 liver mask beside the mesh is the liver, not "tumour 255".
    write(folder, "liver_mask.nrrd", 255 * (array > 0), case.liver_label)
    read = layouts.read_case(folder)
    assert len(read.tumours) == 1
    assert set(np.unique(sitk.GetArrayFromImage(read.labelmap()))) == {0, LIVER_VALUE}
    # The same mask 15 mm off: refused, naming both files.
    shifted = image_like(255 * (array > 0), case.liver_label)
    shifted.SetOrigin(tuple(np.array(shifted.GetOrigin()) + (15.0, 0.0, 0.0)))
    io.write_image(shifted, folder / "liver_mask.nrrd")
    with pytest.raises(InputError, match=r"liver.vtk .* liver_mask.nrrd .* do not describe the same liver"):
        layouts.read_case(folder)
    # A tumour label on another grid than the liver label is placed by its own geometry, not
    # read by array shape: resampled onto the liver grid, with a warning, where it really is.
    other = tmp_path / "grids"
    write(other, "liver.nii.gz", array > 0, case.liver_label)
    moved = image_like(array >= 2, case.liver_label)
    moved.SetOrigin(tuple(np.array(moved.GetOrigin()) + (20.0, 0.0, 0.0)))
    io.write_image(moved, other / "liver_tumor.nii.gz")
    read = layouts.read_case(other)
    assert any("resampled onto the liver image's grid" in w for w in read.warnings)
    assert geometry.centre_of_mass(read.tumours[0]) - geometry.centre_of_mass(case.tumours[0]) == pytest.approx(
        (20.0, 0.0, 0.0), abs=1.0)


def test_explicit_files_may_be_label_images(tmp_path, source):
    case, array, _ = source
    liver = write(tmp_path, "liver.nrrd", array > 0, case.liver_label)
    tumour = write(tmp_path, "t.nrrd", array >= 2, case.liver_label)
    read = layouts.read_case_files(liver=liver, tumours=[tumour])
    assert len(read.tumours) == 2
    assert np.array_equal(sitk.GetArrayFromImage(read.labelmap()), array)
    labels = write(tmp_path, "all.nii.gz", array, case.liver_label)
    assert len(layouts.read_case_files(liver=labels, labels="liverplan").tumours) == 2


def test_label_specifications():
    assert layouts.parse_labels("liver=1,tumor=2-4") == {"liver": (1,), "tumour": (2, 3, 4)}
    assert layouts.parse_labels("task08") == {"vessels": (1,), "tumour": (2,)}
    assert layouts.parse_labels("couinaud")["S5"] == (5,)
    for bad in ("liver", "spleen=3", "liver=1,tumour=1", "liver=x"):
        with pytest.raises(InputError):
            layouts.parse_labels(bad)


@pytest.mark.data
def test_real_case_a_folder_reads_as_before(case_a_dir):
    manifest = layouts.infer_manifest(case_a_dir)
    roles = {entry.path: entry.role for entry in manifest.files}
    assert roles == {
        "liver.vtk": "liver", "liver_tumours.vtk": "tumour", "liver_cysts.vtk": "cyst",
        "portal_vein.vtk": "portal", "hepatic_veins.vtk": "hepatic",
    }
    case = layouts.read_case(case_a_dir)
    assert sorted(case.sources) == ["hepatic", "liver", "portal", "tumour:liver_tumours.vtk"]
    assert case.liver_label is None and case.segments is None and len(case.tumours) == 1
    assert geometry.enclosed_volume_mm3(case.liver) / 1000 == pytest.approx(2316.2, abs=0.05)
    assert geometry.enclosed_volume_mm3(case.tumours[0]) / 1000 == pytest.approx(96.68, abs=0.01)
    assert {k: round(geometry.enclosed_volume_mm3(v) / 1000, 1) for k, v in case.vessels.items()} == {
        "hepatic": 51.2, "portal": 27.3,
    }
    # `liverplan info`'s numbers of the user guide: mesh and voxel (1 mm) volumes.
    rows = {row["structure"]: row for row in io.case_info(case)["structures"]}
    assert round(rows["liver"]["mesh_volume_ml"], 1) == 2316.2 and round(rows["liver"]["voxel_volume_ml"], 1) == 2316.2
    assert round(rows["tumour 1"]["mesh_volume_ml"], 1) == 96.7 and round(rows["tumour 1"]["voxel_volume_ml"], 1) == 96.6


def test_manifest_frame_ras_converts_mesh_files_only(tmp_path):
    tumours = (((42.0, -25.0, 14.0), 7.0),)
    case = phantom.ellipsoid_case((40, 32, 28), tumours, center_mm=(30, -20, 10), spacing_mm=1.5, resolution=96)
    array = sitk.GetArrayFromImage(case.liver_label)
    io.write_mesh(geometry.flip_frame(case.liver), tmp_path / "liver.vtk")  # a RAS model file
    write(tmp_path, "liver_label.nrrd", array > 0, case.liver_label)
    write(tmp_path, "tumours.nrrd", array >= 2, case.liver_label)
    with pytest.raises(InputError, match="do not describe the same liver"):
        layouts.read_case(tmp_path)  # read as LPS, the mesh is mirrored: refused, not chosen
    manifest = layouts.infer_manifest(tmp_path).to_dict() | {"frame": "RAS"}
    (tmp_path / "case.json").write_text(json.dumps(manifest))
    read = layouts.read_case(tmp_path)
    assert np.allclose(geometry.centre_of_mass(read.liver), geometry.centre_of_mass(case.liver), atol=1e-6)
    # The tumours come from the label image (LPS): not flipped.
    centres = np.array([geometry.centre_of_mass(t) for t in read.tumours])
    assert np.allclose(centres, [c for c, _ in tumours], atol=0.5)
    assert np.array_equal(sitk.GetArrayFromImage(read.labelmap()), array)


def write_dicom_series(folder, image: sitk.Image) -> None:
    """One DICOM file per slice (SimpleITK/GDCM), as 3D-IRCADb's MASKS_DICOM folders hold."""
    folder.mkdir(parents=True)
    series = "1.2.826.0.1.3680043.2.1125." + str(abs(hash(folder.name)) % 10**12)
    direction = np.array(image.GetDirection()).reshape(3, 3)
    writer = sitk.ImageFileWriter()
    writer.KeepOriginalImageUIDOn()
    for k in range(image.GetDepth()):
        piece = image[:, :, k]
        position = image.TransformIndexToPhysicalPoint((0, 0, k))
        tags = {
            "0020|000e": series, "0020|000d": series + ".1", "0008|0060": "CT", "0020|0013": str(k + 1),
            "0020|0032": "\\".join(f"{x:.6f}" for x in position),
            "0020|0037": "\\".join(f"{x:.6f}" for x in np.concatenate([direction[:, 0], direction[:, 1]])),
            "0018|0050": f"{image.GetSpacing()[2]:.6f}", "0008|0018": f"{series}.{k + 1}",
        }
        for tag, value in tags.items():
            piece.SetMetaData(tag, value)
        writer.SetImageIO("GDCMImageIO")  # 3D-IRCADb's slice files have no suffix
        writer.SetFileName(str(folder / f"image_{k}"))
        writer.Execute(piece)


def test_ircadb_patient_folder_of_dicom_series(tmp_path, source):
    case, array, vessels = source
    masks = tmp_path / "3Dircadb1.1" / "MASKS_DICOM"
    for name, mask in (("liver", array > 0), ("livertumor01", array == 2), ("livertumor02", array == 3),
                       ("portalvein", vessels["portal"]), ("bone", np.zeros_like(array, bool))):
        write_dicom_series(masks / name, image_like(255 * mask, case.liver_label))
    (tmp_path / "3Dircadb1.1" / "PATIENT_DICOM").mkdir()
    manifest = layouts.infer_manifest(tmp_path / "3Dircadb1.1")
    assert manifest.layout == "3d-ircadb"
    assert {f.path: f.role for f in manifest.files} == {"liver": "liver", "livertumor01": "tumour",
                                                        "livertumor02": "tumour", "portalvein": "portal"}
    read = layouts.read_case(tmp_path / "3Dircadb1.1")
    assert np.allclose(read.liver_label.GetSpacing(), case.liver_label.GetSpacing(), atol=1e-5)
    assert np.allclose(read.liver_label.GetOrigin(), case.liver_label.GetOrigin(), atol=1e-4)
    assert np.array_equal(sitk.GetArrayFromImage(read.labelmap()), array)
    assert set(read.vessels) == {"portal"} and len(read.tumours) == 2
    assert len(io.sha256_of(read.sources["liver_label"])) == 64  # a folder has an input identity too


def test_couinaud_label_image_gives_the_liver_and_its_segments(tmp_path, source):
    case, array, _ = source
    centres = phantom._voxel_centres(case.liver_label)
    sector = np.where(array > 0, 1 + 2 * (centres[..., 0] > 0) + (centres[..., 2] > 0), 0)
    write(tmp_path, "couinaud.nii.gz", sector, case.liver_label)  # values 1..4: S1..S4
    write(tmp_path, "tumours.nii.gz", array >= 2, case.liver_label)
    manifest = layouts.infer_manifest(tmp_path)
    assert {f.path: f.role for f in manifest.files} == {"couinaud.nii.gz": "labels", "tumours.nii.gz": "tumour"}
    read = layouts.read_case(tmp_path)
    assert np.array_equal(sitk.GetArrayFromImage(read.labelmap()), array)  # the liver is the segments' union
    assert np.array_equal(sitk.GetArrayFromImage(read.segments), sector)
    info = io.case_info(read)
    assert set(info["couinaud_segments_ml"]) == {"S1", "S2", "S3", "S4"}
    assert sum(info["couinaud_segments_ml"].values()) == pytest.approx(np.count_nonzero(array) * 1.5**3 / 1000)


def test_a_tumour_mask_outside_the_liver_is_refused(tmp_path, source):
    case, array, _ = source
    tumour = np.zeros_like(array, bool)
    tumour[2:6, 2:6, 2:6] = True  # in the image corner, 3 voxels from the liver's box
    write(tmp_path, "liver.nii.gz", array > 0, case.liver_label)
    write(tmp_path, "liver_tumor.nii.gz", (array >= 2) | tumour, case.liver_label)
    with pytest.raises(InputError, match=r"tumour 3 \(0.22 ml at .*\) lies outside the liver mask"):
        layouts.read_case(tmp_path)
