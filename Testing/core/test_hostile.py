"""The hostile-input corpus: every way a real file or option can be wrong, run as a user runs it.

Each kind rebuilds one bad input from a clean phantom case (or from liver-case-a, where
the kind needs a real liver) and asserts the exit code, the message and, when a plan is
produced, numbers equal to the clean baseline of the same run. Nothing may crash, print a
traceback or return a wrong number without a word.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

from liverplan import geometry, io, phantom
from liverplan.commands import EXIT_INPUT, EXIT_OK

ROOT = Path(__file__).resolve().parents[2]
#: The issue's reference points on liver-case-a.
PIPE = ("--pi=-73.7895,-220.1495,-270.1202", "--pe=26.6927,-220.1495,-270.1202")
#: The phantom's tumour and reference points (a margin of about 12 mm, one loop).
TUMOUR = ((50.0, -15.0, 10.0), 12.0)
PHANTOM_PIPE = ("--pi=25,-7.5,5", "--pe=229.9,-15,10")
#: Coarse voxels keep the phantom kinds fast; the baseline uses the same.
FAST = ("--spacing", "2", "--no-render", "--no-report")


def run(*args, cwd=None, limit_file_bytes=None, shell_suffix=""):
    """The command line in a subprocess (a crash must not take the test run with it)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "LiverResectionPlanning"), VTK_SMP_BACKEND_IN_USE="STDThread")

    def limit():
        if limit_file_bytes is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_file_bytes, limit_file_bytes))

    command = [sys.executable, "-m", "liverplan.cli", *map(os.fsdecode, args)]
    if shell_suffix:
        line = " ".join(_quote(part) for part in command) + " " + shell_suffix
        return subprocess.run(["bash", "-c", line], capture_output=True, text=True, encoding="utf-8", cwd=cwd, env=env, timeout=600,
                              errors="backslashreplace")
    return subprocess.run(command, capture_output=True, text=True, encoding="utf-8", cwd=cwd, env=env, timeout=600,
                          preexec_fn=limit, errors="backslashreplace")


def _quote(text: str) -> str:
    return "'" + text.replace("'", "'\\''") + "'"


def assert_clean_failure(result, code, message):
    assert result.returncode == code, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout, result.stderr
    assert message.lower() in (result.stderr + result.stdout).lower(), result.stderr


def numbers(summary: dict) -> tuple:
    volumes = summary["volumes"]
    return (volumes["resected_ml"], volumes["total_ml"], volumes["tumour_ml"],
            tuple(m["min_mm"] for m in summary["margins"]), len(summary["vessel_contacts"]))


def assert_same_numbers(summary: dict, baseline: dict):
    """The same plan up to the renumbering of a mesh's vertices by a repair: that moves the
    contour's first point, hence the fitted surface by micrometres (a voxel or two)."""
    got, want = numbers(summary), numbers(baseline)
    assert got[:3] == pytest.approx(want[:3], rel=1e-4)
    assert got[3] == pytest.approx(want[3], abs=0.01)
    assert got[4] == want[4]


def plan_json(result) -> dict:
    assert result.returncode == EXIT_OK, result.stderr
    return json.loads(result.stdout)


# ------------------------------------------------------------------ clean cases and baselines

def write_phantom(folder: Path) -> Path:
    case = phantom.ellipsoid_case(tumours=(TUMOUR,), resolution=96)
    folder.mkdir(parents=True, exist_ok=True)
    io.write_mesh(case.liver, folder / "liver.vtk")
    io.write_mesh(case.tumours[0], folder / "tumour.vtk")
    for role, vessel in case.vessels.items():
        io.write_mesh(vessel, folder / f"{role}.vtk")
    return folder


def write_label_phantom(folder: Path) -> tuple[Path, sitk.Image]:
    case = phantom.ellipsoid_case(semi_axes_mm=(45.0, 35.0, 30.0), tumours=(((20.0, -5.0, 5.0), 8.0),),
                                  spacing_mm=(1.5, 1.5, 1.5), vessels=False)
    folder.mkdir(parents=True, exist_ok=True)
    label = sitk.GetArrayFromImage(case.liver_label)
    liver = sitk.GetImageFromArray((label > 0).astype(np.uint8))
    liver.CopyInformation(case.liver_label)
    tumour = sitk.GetImageFromArray((label >= 2).astype(np.uint8))
    tumour.CopyInformation(case.liver_label)
    io.write_image(liver, folder / "liver.nrrd")
    io.write_image(tumour, folder / "tumour.nrrd")
    return folder, tumour


def clean_phantom(root: Path) -> tuple[Path, dict]:
    """The clean phantom folder and its plan summary (the baseline of the mesh kinds)."""
    folder = write_phantom(root / "phantom")
    summary = plan_json(run("plan", folder, *PHANTOM_PIPE, *FAST, "--out", root / "out", "--json", "--quiet"))
    assert not summary["warnings"], summary["warnings"]
    return folder, summary


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return clean_phantom(tmp_path_factory.mktemp("clean"))


@pytest.fixture(scope="module")
def clean_labels(tmp_path_factory):
    root = tmp_path_factory.mktemp("labels")
    folder, tumour = write_label_phantom(root / "labels")
    summary = plan_json(run("plan", folder, "--no-render", "--no-report", "--out", root / "out", "--json", "--quiet"))
    return folder, tumour, summary


def copy_case(source: Path, target: Path) -> Path:
    shutil.copytree(source, target)
    return target


def flip_triangles(mesh, fraction: float, *, seed: int = 17):
    points, triangles = geometry.points_of(mesh), geometry.triangles_of(mesh).copy()
    chosen = np.random.default_rng(seed).random(len(triangles)) < fraction if fraction < 1 else np.ones(len(triangles), bool)
    triangles[chosen] = triangles[chosen][:, [0, 2, 1]]
    return geometry.polydata_from_arrays(points, triangles)


# ------------------------------------------------------------------ kind 1: orientation and topology

ORIENTATION_KINDS = {
    "liver inside out": ("liver.vtk", 1.0),
    "liver 30 % flipped": ("liver.vtk", 0.3),
    "tumour 30 % flipped": ("tumour.vtk", 0.3),
    "tumour inside out": ("tumour.vtk", 1.0),
    "portal vein inside out": ("portal.vtk", 1.0),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", ORIENTATION_KINDS)
def test_flipped_triangles_are_repaired_with_a_warning(tmp_path, clean, kind):
    source, baseline = clean
    name, fraction = ORIENTATION_KINDS[kind]
    folder = copy_case(source, tmp_path / "case")
    io.write_mesh(flip_triangles(io.read_mesh(folder / name), fraction), folder / name)
    info = run("info", folder, "--json")
    assert info.returncode == EXIT_OK, info.stderr
    report = json.loads(info.stdout)
    assert any("faced inward" in w for w in report["warnings"]), report
    structure = {"liver.vtk": "liver", "tumour.vtk": "tumour 1", "portal.vtk": "portal"}[name]
    clean_info = json.loads(run("info", source, "--json").stdout)
    volume = {row["structure"]: row["mesh_volume_ml"] for row in report["structures"]}[structure]
    assert volume == pytest.approx({r["structure"]: r["mesh_volume_ml"] for r in clean_info["structures"]}[structure])
    summary = plan_json(run("plan", folder, *PHANTOM_PIPE, *FAST, "--out", tmp_path / "out", "--json", "--quiet"))
    assert_same_numbers(summary, baseline)
    assert any("faced inward" in w for w in summary["warnings"])


@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.3, 0.5, 0.7, 1.0])
def test_orientation_repair_restores_the_outward_mesh_exactly(fraction):
    """Property: any set of flipped triangles, in a mesh of two separate solids, is undone."""
    from liverplan.kernels.validation import orient_outward

    clean_mesh = two_spheres((80.0, 0.0, 0.0))
    for seed in range(3):
        flipped = flip_triangles(clean_mesh, fraction, seed=seed)
        repaired, warnings = orient_outward(flipped, "mesh")
        assert np.array_equal(geometry.triangles_of(repaired), geometry.triangles_of(clean_mesh))
        changed = int(np.sum(np.any(geometry.triangles_of(flipped) != geometry.triangles_of(clean_mesh), axis=1)))
        assert bool(warnings) == (changed > 0)
        if changed:
            assert f"{changed} of {len(geometry.triangles_of(clean_mesh))} triangles" in warnings[0]


def two_spheres(offset, *, inner_reversed=False, radius=(30.0, 30.0)):
    first = phantom.sphere_mesh((0, 0, 0), radius[0], resolution=48)
    second = phantom.sphere_mesh(offset, radius[1], resolution=48)
    p1, t1 = geometry.points_of(first), geometry.triangles_of(first)
    p2, t2 = geometry.points_of(second), geometry.triangles_of(second)
    if inner_reversed:
        t2 = t2[:, [0, 2, 1]]
    return geometry.polydata_from_arrays(np.vstack([p1, p2]), np.vstack([t1, t2 + len(p1)]))


TOPOLOGY_KINDS = {
    "two overlapping copies": (dict(offset=(20.0, 0.0, 0.0)), "overlaps itself"),
    "inverted region inside": (dict(offset=(0.0, 0.0, 0.0), inner_reversed=True, radius=(30.0, 15.0)), "ambiguous"),
}


@pytest.mark.parametrize("kind", TOPOLOGY_KINDS)
def test_self_overlapping_or_ambiguous_liver_is_refused(tmp_path, kind):
    options, message = TOPOLOGY_KINDS[kind]
    folder = tmp_path / "case"
    folder.mkdir()
    io.write_mesh(two_spheres(**options), folder / "liver.vtk")
    io.write_mesh(phantom.sphere_mesh((5, 0, 0), 6.0, resolution=32), folder / "tumour.vtk")
    assert_clean_failure(run("info", folder), EXIT_INPUT, message)
    assert_clean_failure(run("plan", folder, *FAST, "--out", tmp_path / "out"), EXIT_INPUT, message)


# ------------------------------------------------------------------ kind 2: geometry consistency

def test_tumour_image_on_another_grid_is_resampled(tmp_path, clean_labels):
    """A cropped tumour image (other origin and size, same physical tumour): same numbers."""
    source, tumour, baseline = clean_labels
    folder = copy_case(source, tmp_path / "case")
    array = sitk.GetArrayFromImage(tumour)
    nz = np.argwhere(array)
    low, high = nz.min(axis=0) - 2, nz.max(axis=0) + 3
    cropped = sitk.RegionOfInterest(tumour, [int(v) for v in (high - low)[::-1]], [int(v) for v in low[::-1]])
    io.write_image(cropped, folder / "tumour.nrrd")
    summary = plan_json(run("plan", folder, "--no-render", "--no-report", "--out", tmp_path / "out", "--json", "--quiet"))
    assert any("resampled onto the liver image's grid" in w for w in summary["warnings"])
    assert_same_numbers(summary, baseline)


def shifted(image: sitk.Image, *, origin_mm=(0, 0, 0), spacing=None, direction=None) -> sitk.Image:
    moved = sitk.Image(image)
    moved.SetOrigin(tuple(np.add(image.GetOrigin(), origin_mm)))
    if spacing is not None:
        moved.SetSpacing(spacing)
    if direction is not None:
        moved.SetDirection(direction)
    return moved


SKEW = (0.7071, 0.7071, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
LABEL_KINDS = {
    "tumour origin +60 mm": (lambda t: shifted(t, origin_mm=(60.0, 0, 0)), "tumour.nrrd", EXIT_INPUT, "outside"),
    "tumour spacing doubled": (lambda t: shifted(t, spacing=(3.0, 3.0, 3.0)), "tumour.nrrd", EXIT_INPUT, "outside"),
    "non-orthonormal direction": (lambda t: shifted(t, direction=SKEW), "liver.nrrd", EXIT_INPUT, "not orthonormal"),
    "float probability tumour": (
        lambda t: sitk.Cast(t, sitk.sitkFloat32) * 0.37 + sitk.Cast(t, sitk.sitkFloat32) * 0.01, "tumour.nrrd",
        EXIT_INPUT, "non-integer"),
    "uint16 tumour of 300 labels": (
        lambda t: _many_labels(t, 300), "tumour.nrrd", EXIT_INPUT, "at most 253"),
}


def _many_labels(tumour: sitk.Image, count: int) -> sitk.Image:
    array = sitk.GetArrayFromImage(tumour).astype(np.uint16)
    inside = np.flatnonzero(array)
    array.flat[inside] = 1 + np.arange(len(inside)) % count
    image = sitk.GetImageFromArray(array)
    image.CopyInformation(tumour)
    return image


@pytest.mark.parametrize("kind", LABEL_KINDS)
def test_label_images_compared_by_full_geometry(tmp_path, clean_labels, kind):
    source, tumour, _ = clean_labels
    make, name, code, message = LABEL_KINDS[kind]
    folder = copy_case(source, tmp_path / "case")
    original = io.read_image(folder / name) if name == "liver.nrrd" else tumour
    sitk.WriteImage(make(original), str(folder / name))
    result = run("plan", folder, "--no-render", "--no-report", "--out", tmp_path / "out", "--json", "--quiet")
    if code == EXIT_OK:
        summary = plan_json(result)
        assert any(message in w for w in summary["warnings"]), summary["warnings"]
    else:
        assert_clean_failure(result, code, message)


def test_uint16_tumour_image_plans_as_uint8(tmp_path, clean_labels):
    source, tumour, baseline = clean_labels
    folder = copy_case(source, tmp_path / "case")
    io.write_image(sitk.Cast(tumour, sitk.sitkUInt16) * 1000, folder / "tumour.nrrd")
    summary = plan_json(run("plan", folder, "--no-render", "--no-report", "--out", tmp_path / "out", "--json", "--quiet"))
    assert_same_numbers(summary, baseline)


PLACEMENT_KINDS = {
    # The phantom liver is the ellipsoid (90, 70, 60) mm about the origin.
    "tumour outside the liver, in its bounding box": ("tumour.vtk", (80.0, 60.0, 0.0), 6.0, EXIT_INPUT, "entirely outside"),
    "tumour partly outside": ("tumour.vtk", (85.0, 0.0, 0.0), 12.0, EXIT_OK, "outside the liver surface"),
    "vessel outside the liver": ("portal.vtk", (0.0, 0.0, 150.0), 5.0, EXIT_INPUT, "entirely outside"),
}


@pytest.mark.parametrize("kind", PLACEMENT_KINDS)
def test_structures_must_lie_in_the_liver(tmp_path, clean, kind):
    source, _ = clean
    name, centre, radius, code, message = PLACEMENT_KINDS[kind]
    folder = copy_case(source, tmp_path / "case")
    io.write_mesh(phantom.sphere_mesh(centre, radius, resolution=32), folder / name)
    result = run("info", folder, "--json")
    if code == EXIT_OK:
        assert result.returncode == EXIT_OK, result.stderr
        assert any(message in w for w in json.loads(result.stdout)["warnings"])
    else:
        assert_clean_failure(result, code, message)


@pytest.mark.slow
def test_coarse_voxels_give_a_plan_warning(tmp_path, clean):
    source, _ = clean
    result = run("plan", source, *PHANTOM_PIPE, "--spacing", "25", "--no-render", "--no-report",
                 "--out", tmp_path / "out", "--json", "--quiet")
    summary = plan_json(result)
    assert any("liver voxels" in w for w in summary["warnings"]), summary["warnings"]
    assert any("larger than tumour 1's radius" in w for w in summary["warnings"]), summary["warnings"]


# ------------------------------------------------------------------ kind 4: bounded resources

LEGACY = b"# vtk DataFile Version 3.0\nhostile\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\n"
MESH_FILE_KINDS = {
    "vtk point id 99999999": ("liver.vtk", LEGACY + b"POLYGONS 1 4\n3 0 1 99999999\n", "refers to point 99999999"),
    "vtk 1e9-vertex polygon in 200 bytes": (
        "liver.vtk", LEGACY + b"POLYGONS 1 1000000001\n1000000000 0 1 2\n", "need at least 1000000001 bytes"),
    "vtk 1e9 points declared": ("liver.vtk", LEGACY.replace(b"POINTS 3", b"POINTS 1000000000"), "need at least"),
    "vtk cell of 1e9 vertices in a list of 4": (
        "liver.vtk", LEGACY + b"POLYGONS 1 4\n1000000000 0 1 2\n", "declares 1000000000 vertices"),
    "vtk 5.1 offsets past the connectivity": (
        "liver.vtk", LEGACY.replace(b"3.0", b"5.1") + b"POLYGONS 2 3\nOFFSETS vtktypeint64\n0 1000000000\n"
        b"CONNECTIVITY vtktypeint64\n0 1 2\n", "inconsistent"),
    "obj face index 99999": ("liver.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999\n", "refers to point 99998"),
    "ply declaring 99999999999 vertices": (
        "liver.ply",
        b"ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\n"
        b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
        "need at least"),
    "vtp connectivity 77777 over 3 points": (
        "liver.vtp",
        b'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">\n'
        b'<PolyData><Piece NumberOfPoints="3" NumberOfVerts="0" NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="1">\n'
        b'<Points><DataArray type="Float32" NumberOfComponents="3" format="ascii">0 0 0 1 0 0 0 1 0</DataArray></Points>\n'
        b'<Polys><DataArray type="Int64" Name="connectivity" format="ascii">0 1 77777</DataArray>\n'
        b'<DataArray type="Int64" Name="offsets" format="ascii">3</DataArray></Polys>\n'
        b"</Piece></PolyData></VTKFile>\n",
        "refers to point 77777"),
    "vtp declaring 1e12 points": (
        "liver.vtp",
        b'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">\n'
        b'<PolyData><Piece NumberOfPoints="1000000000000" NumberOfPolys="1">\n</Piece></PolyData></VTKFile>\n',
        "need at least"),
    "binary stl declaring 1e9 triangles": ("liver.stl", b"\0" * 80 + np.uint32(10**9).tobytes() + b"\0" * 50,
                                           "need at least"),
    "mesh coordinates 1e300": ("liver.vtk", LEGACY.replace(b"1 0 0 0 1 0", b"1e300 0 0 0 1 0")
                               .replace(b"float", b"double") + b"POLYGONS 1 4\n3 0 1 2\n", "beyond"),
}


@pytest.mark.parametrize("kind", MESH_FILE_KINDS)
def test_hostile_mesh_files_are_refused_before_allocating(tmp_path, clean, kind):
    source, _ = clean
    name, data, message = MESH_FILE_KINDS[kind]
    folder = copy_case(source, tmp_path / "case")
    (folder / "liver.vtk").unlink()
    (folder / name).write_bytes(data)
    result = run("info", folder)
    assert_clean_failure(result, EXIT_INPUT, message)
    assert name in result.stderr
    limited = run("plan", "--liver", folder / name, "--tumour", folder / "tumour.vtk", *FAST, "--out", tmp_path / "o")
    assert_clean_failure(limited, EXIT_INPUT, message)


# ------------------------------------------------------------------ the real liver (liver-case-a)

@pytest.mark.slow
@pytest.mark.data
def test_real_liver_inside_out_gives_the_baseline(tmp_path, case_a_dir):
    clean_run = plan_json(run("plan", case_a_dir, *PIPE, "--no-render", "--no-report", "--out", tmp_path / "clean",
                              "--json", "--quiet"))
    folder = copy_case(case_a_dir, tmp_path / "case")
    (folder / "liver.vtk").chmod(0o644)
    io.write_mesh(flip_triangles(io.read_mesh(folder / "liver.vtk"), 1.0), folder / "liver.vtk")
    summary = plan_json(run("plan", folder, *PIPE, "--no-render", "--no-report", "--out", tmp_path / "out",
                            "--json", "--quiet"))
    assert_same_numbers(summary, clean_run)
    assert any("faced inward" in w for w in summary["warnings"])


@pytest.mark.slow
@pytest.mark.data
def test_real_liver_and_tumour_partly_flipped_give_the_baseline(tmp_path, case_a_dir):
    clean_run = plan_json(run("plan", case_a_dir, *PIPE, "--spacing", "2", "--no-render", "--no-report",
                              "--out", tmp_path / "clean", "--json", "--quiet"))
    folder = copy_case(case_a_dir, tmp_path / "case")
    for name in ("liver.vtk", "liver_tumours.vtk"):
        (folder / name).chmod(0o644)
        io.write_mesh(flip_triangles(io.read_mesh(folder / name), 0.3), folder / name)
    info = json.loads(run("info", folder, "--json").stdout)
    assert {r["structure"]: round(r["mesh_volume_ml"], 1) for r in info["structures"]}["liver"] == 2316.2
    summary = plan_json(run("plan", folder, *PIPE, "--spacing", "2", "--no-render", "--no-report",
                            "--out", tmp_path / "out", "--json", "--quiet"))
    assert_same_numbers(summary, clean_run)


REAL_REFUSALS = {
    "two overlapping copies of the liver": "overlaps itself",
    "tumour 19 mm outside the liver": "entirely outside",
}


@pytest.mark.data
@pytest.mark.parametrize("kind", REAL_REFUSALS)
def test_real_liver_refusals(tmp_path, case_a_dir, case_a, kind):
    folder = copy_case(case_a_dir, tmp_path / "case")
    for path in folder.iterdir():
        path.chmod(0o644)
    if kind.startswith("two"):
        points, triangles = geometry.points_of(case_a.liver), geometry.triangles_of(case_a.liver)
        both = geometry.polydata_from_arrays(np.vstack([points, points + [15.0, 0, 0]]),
                                             np.vstack([triangles, triangles + len(points)]))
        io.write_mesh(both, folder / "liver.vtk")
    else:
        # Move the tumour outward along the line from the liver's centre until it is 19 mm past the surface.
        tumour = case_a.tumours[0]
        centre, liver_centre = geometry.centre_of_mass(tumour), geometry.centre_of_mass(case_a.liver)
        direction = (centre - liver_centre) / np.linalg.norm(centre - liver_centre)
        liver_points = geometry.points_of(case_a.liver)
        reach = np.max((liver_points - centre) @ direction)
        depth = np.max((geometry.points_of(tumour) - centre) @ -direction)
        moved = geometry.polydata_from_arrays(geometry.points_of(tumour) + (reach + depth + 19.0) * direction,
                                              geometry.triangles_of(tumour))
        io.write_mesh(moved, folder / "liver_tumours.vtk")
    assert_clean_failure(run("info", folder), EXIT_INPUT, REAL_REFUSALS[kind])
