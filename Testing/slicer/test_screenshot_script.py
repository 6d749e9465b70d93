"""scripts/screenshot.py, the script that renders Resources/Screenshot1.png, run on a
phantom case folder: it writes a PNG of the requested size showing the plan.

Oracles: the PNG header (signature, width, height), pixels that are not background (the
render shows something), and the script's refusal of one reference point without the other.
"""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import pytest

from liverplan import io, phantom
from liverplan.outputs.render import opengl_backend

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "screenshot.py"


def test_the_screenshot_script_renders_a_phantom_plan(tmp_path):
    if opengl_backend() is None:
        pytest.skip("offscreen rendering needs EGL or OSMesa (see liverplan.outputs.render.opengl_available)")
    case = phantom.ellipsoid_case(semi_axes_mm=(50, 40, 35), tumours=(((18, -5, 4), 8.0),), resolution=64, vessels=False)
    folder = tmp_path / "case"
    folder.mkdir()
    io.write_mesh(case.liver, folder / "liver.vtk")
    io.write_mesh(case.tumours[0], folder / "tumour.vtk")
    out = tmp_path / "shots" / "shot.png"
    run = subprocess.run(
        [sys.executable, str(SCRIPT), str(folder), "--out", str(out), "--size", "320", "240", "--mesh-resolution", "60"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", data[16:24]) == (320, 240)
    assert "resected" in run.stderr and "remnant" in run.stderr
    import vtk

    reader = vtk.vtkPNGReader()
    reader.SetFileName(str(out))
    reader.Update()
    low, high = reader.GetOutput().GetPointData().GetScalars().GetRange(0)
    assert high - low > 50  # not a blank image


def test_the_screenshot_script_needs_both_points(tmp_path):
    run = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path), "--pi=1,2,3", "--out", str(tmp_path / "x.png")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2 and "give both --pi and --pe" in run.stderr
    assert not (tmp_path / "x.png").exists()
