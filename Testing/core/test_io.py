"""io: meshes and images in and out, cases from folders, clear errors for bad files."""

from __future__ import annotations

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import InputError, geometry, io, layouts, phantom

from .test_phantom import OBLIQUE


@pytest.mark.parametrize("suffix", [".vtk", ".vtp", ".stl", ".ply", ".obj"])
def test_mesh_round_trip(tmp_path, suffix):
    mesh = phantom.sphere_mesh((1, 2, 3), 10.0, resolution=32)
    path = io.write_mesh(mesh, tmp_path / f"sphere{suffix}")
    back = io.read_mesh(path)
    assert geometry.is_closed(back)
    assert geometry.enclosed_volume_mm3(back) == pytest.approx(geometry.enclosed_volume_mm3(mesh), rel=1e-5)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def write_bytes(path, data: bytes):
    path.write_bytes(data)
    return path


def test_bad_mesh_files_name_the_file(tmp_path):
    good = io.write_mesh(phantom.sphere_mesh((0, 0, 0), 5.0, resolution=16), tmp_path / "good.vtk")
    content = good.read_bytes()
    cases = {
        "empty.vtk": b"",
        "truncated.vtk": content[: len(content) // 3],
        "garbage.vtk": b"this is not a mesh\n" * 20,
        "garbage.stl": b"\x00\x01 not an stl",
        "nan.vtk": b"# vtk DataFile Version 4.2\nnan\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n"
        b"0 0 0 1 0 nan 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n",
        "points.vtk": b"# vtk DataFile Version 4.2\npts\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n"
        b"0 0 0 1 0 0 0 1 0\nVERTICES 1 4\n3 0 1 2\n",
    }
    for name, data in cases.items():
        path = write_bytes(tmp_path / name, data)
        with pytest.raises(InputError) as error:
            io.read_mesh(path)
        assert name in str(error.value), (name, str(error.value))
    with pytest.raises(InputError, match="not found"):
        io.read_mesh(tmp_path / "missing.vtk")
    with pytest.raises(InputError, match="unknown mesh format"):
        io.read_mesh(tmp_path / "mesh.xyz")


def test_images_and_non_mesh_images(tmp_path):
    case = phantom.ellipsoid_case(spacing_mm=(2, 2, 3), direction=OBLIQUE.ravel(), vessels=False)
    for suffix in (".nrrd", ".nii.gz", ".mha"):
        path = io.write_image(case.liver_label, tmp_path / f"liver{suffix}")
        back = io.read_image(path)
        assert np.array_equal(sitk.GetArrayViewFromImage(back), sitk.GetArrayViewFromImage(case.liver_label))
        assert np.allclose(back.GetDirection(), case.liver_label.GetDirection(), atol=1e-6)
    # An image file is not a mesh, and garbage is not an image.
    with pytest.raises(InputError, match="liver.nrrd"):
        io.read_mesh(tmp_path / "liver.nrrd")
    with pytest.raises(InputError, match="junk.nrrd"):
        io.read_image(write_bytes(tmp_path / "junk.nrrd", b"NRRD0004\nnonsense\n"))


@pytest.fixture(scope="module")
def small_case():
    return phantom.ellipsoid_case(
        semi_axes_mm=(40, 30, 25),
        tumours=(((12, -6, 5), 7.0),),
        spacing_mm=(1.0, 1.2, 1.5),
        direction=OBLIQUE.ravel(),
        center_mm=(5, -8, 12),
        vessels=False,
    )


def test_case_from_separate_label_images(tmp_path, small_case):
    array = sitk.GetArrayFromImage(small_case.liver_label)
    liver = sitk.GetImageFromArray((array > 0).astype(np.uint8))
    liver.CopyInformation(small_case.liver_label)
    tumour = sitk.GetImageFromArray((array == 2).astype(np.uint8))
    tumour.CopyInformation(small_case.liver_label)
    io.write_image(liver, tmp_path / "Liver.nii.gz")
    io.write_image(tumour, tmp_path / "tumor.nrrd")
    case = layouts.read_case(tmp_path)
    assert len(case.tumours) == 1
    assert geometry.is_closed(case.liver)
    assert geometry.enclosed_volume_mm3(case.liver) / 1000 == pytest.approx(small_case.truth["liver_ml"], rel=0.01)
    assert np.allclose(geometry.centre_of_mass(case.tumours[0]), small_case.truth["tumour_centres_mm"][0], atol=0.3)
    assert np.count_nonzero(sitk.GetArrayFromImage(case.labelmap()) == 2) == np.count_nonzero(array == 2)


def test_case_from_slicer_segmentation(tmp_path, small_case):
    array = sitk.GetArrayFromImage(small_case.liver_label)
    seg = sitk.GetImageFromArray(np.where(array == 2, 5, np.where(array == 1, 3, 0)).astype(np.uint8))
    seg.CopyInformation(small_case.liver_label)
    for index, (name, value) in enumerate((("Liver", 3), ("Tumor 1", 5))):
        seg.SetMetaData(f"Segment{index}_Name", name)
        seg.SetMetaData(f"Segment{index}_LabelValue", str(value))
        seg.SetMetaData(f"Segment{index}_Layer", "0")
    io.write_image(seg, tmp_path / "case.seg.nrrd")
    case = layouts.read_case(tmp_path)
    assert len(case.tumours) == 1
    label = sitk.GetArrayFromImage(case.labelmap())
    assert np.count_nonzero(label == 2) == np.count_nonzero(array == 2)
    assert np.count_nonzero(label == 1) == np.count_nonzero(array == 1)
    tumour_volume = geometry.enclosed_volume_mm3(case.tumours[0]) / 1000
    assert tumour_volume == pytest.approx(small_case.truth["tumour_ml"][0], rel=0.06)


def test_read_case_errors(tmp_path):
    with pytest.raises(InputError, match="not a folder"):
        layouts.read_case(tmp_path / "nope")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="no liver file"):
        layouts.read_case(tmp_path)


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    target = io.write_text(tmp_path / "plan.json", "old")
    with pytest.raises(RuntimeError):
        with io.atomic_path(target) as temporary:
            temporary.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text(encoding="utf-8") == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]


@pytest.mark.data
def test_real_case_a(case_a, case_a_dir):
    assert len(case_a.tumours) == 1
    assert set(case_a.vessels) == {"portal", "hepatic"}
    assert geometry.enclosed_volume_mm3(case_a.liver) / 1000 == pytest.approx(2316.0, abs=1.0)
    assert geometry.is_closed(case_a.liver)
    assert geometry.enclosed_volume_mm3(case_a.tumours[0]) / 1000 == pytest.approx(96.7, abs=0.1)
    assert case_a.sources["liver"].endswith("liver.vtk")
    label = case_a.labelmap(1.0)
    voxels_ml = np.count_nonzero(sitk.GetArrayViewFromImage(label)) / 1000
    assert voxels_ml == pytest.approx(2316.0, rel=0.01)
