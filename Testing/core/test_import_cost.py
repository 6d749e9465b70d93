"""Import cost guards: the package imports the VTK modules it uses, never the whole of VTK.

``import vtk`` loads every VTK module (about half a second at each start of the command
line); the package imports its classes from ``vtkmodules.*`` instead, and only the outputs
load the OpenGL rendering modules. Checked in fresh processes (not timed).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "LiverResectionPlanning" / "liverplan"


def _modules_after(code: str) -> set[str]:
    environment = dict(os.environ, PYTHONPATH=str(PACKAGE.parent))
    script = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=environment, check=True)
    return set(json.loads(result.stdout.splitlines()[-1]))


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_imports_the_whole_of_vtk(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            assert all(alias.name != "vtk" for alias in node.names), f"{path.name}:{node.lineno} imports vtk"
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            assert node.module.split(".")[0] != "vtk", f"{path.name}:{node.lineno} imports from {node.module}"


def test_planning_loads_neither_vtk_nor_opengl():
    loaded = _modules_after("import liverplan.cli, liverplan.commands, liverplan.planning.planner, liverplan.cases.layouts")
    assert "vtk" not in loaded
    assert "vtkmodules.all" not in loaded
    assert "vtkmodules.vtkRenderingOpenGL2" not in loaded
    assert "matplotlib" not in loaded


def test_the_renders_load_their_factory_overrides():
    # vtkRenderWindow() and vtkTextRenderer() need these modules' overrides to draw at all.
    loaded = _modules_after("import liverplan.outputs.render, liverplan.outputs.resectogram_drawing")
    assert {"vtkmodules.vtkRenderingOpenGL2", "vtkmodules.vtkRenderingFreeType"} <= loaded
    assert "vtk" not in loaded
