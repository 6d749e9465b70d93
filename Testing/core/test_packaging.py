"""Packaging: the Slicer CMake lists every shipped .py; the core never loads Slicer or Qt."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import liverplan

ROOT = Path(__file__).resolve().parents[2]
MODULE_DIR = ROOT / "LiverResectionPlanning"


def listed_scripts() -> set[str]:
    text = (MODULE_DIR / "CMakeLists.txt").read_text(encoding="utf-8")
    block = re.search(r"set\(MODULE_PYTHON_SCRIPTS(.*?)\)", text, re.S).group(1)
    return {line.strip().replace("${MODULE_NAME}", "LiverResectionPlanning") for line in block.splitlines() if line.strip()}


def test_every_python_file_is_listed_in_the_module_cmake():
    shipped = {
        str(p.relative_to(MODULE_DIR))
        for p in MODULE_DIR.rglob("*.py")
        if "egg-info" not in str(p) and "__pycache__" not in p.parts
    }
    listed = listed_scripts()
    assert shipped - listed == set(), "add these to MODULE_PYTHON_SCRIPTS in LiverResectionPlanning/CMakeLists.txt"
    assert listed - shipped == set(), "MODULE_PYTHON_SCRIPTS lists files that do not exist"


def test_listed_resources_exist():
    text = (MODULE_DIR / "CMakeLists.txt").read_text(encoding="utf-8")
    block = re.search(r"set\(MODULE_PYTHON_RESOURCES(.*?)\)", text, re.S).group(1)
    for line in filter(None, (line.strip() for line in block.splitlines())):
        assert (MODULE_DIR / line.replace("${MODULE_NAME}", "LiverResectionPlanning")).is_file(), line


def test_importing_every_module_loads_no_slicer_or_qt():
    modules = sorted(package_modules())
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in {'slicer', 'qt', 'ctk', 'sitkUtils', 'PythonQt', 'mrml'})\n"
        "print(','.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, encoding="utf-8", cwd=MODULE_DIR, check=True
    )
    assert result.stdout.strip() == ""


def test_version_is_exposed():
    assert re.fullmatch(r"\d+\.\d+\.\d+", liverplan.__version__)


def test_extension_cmake_has_the_index_fields():
    text = (ROOT / "CMakeLists.txt").read_text(encoding="utf-8")
    for field in ("EXTENSION_HOMEPAGE", "EXTENSION_CATEGORY", "EXTENSION_DESCRIPTION", "EXTENSION_ICONURL",
                  "EXTENSION_SCREENSHOTURLS", "EXTENSION_DEPENDS", "find_package(Slicer",
                  "add_subdirectory(LiverResectionPlanning)", "Slicer_EXTENSION_GENERATE_CONFIG",
                  "Slicer_EXTENSION_CPACK"):
        assert field in text, field
    assert 'set(EXTENSION_CATEGORY "Planning")' in text  # an Extensions Index category


def package_modules() -> dict[str, Path]:
    """{dotted module name: file} of every module of liverplan, subpackages included."""
    root = MODULE_DIR / "liverplan"
    modules = {}
    for path in root.rglob("*.py"):
        if "__pycache__" in path.parts:
            continue
        parts = ("liverplan", *path.relative_to(root).with_suffix("").parts)
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def test_every_module_is_reachable_from_the_package():
    stages = {name for name in package_modules() if name.count(".") >= 1 and name.split(".")[-1] not in liverplan.LAYERS}
    assert {name.split(".")[-1] for name in stages} == set(liverplan._SUBMODULES)
    for name in stages:
        assert getattr(liverplan, name.split(".")[-1]).__name__ == name
    for layer in liverplan.LAYERS:
        assert getattr(liverplan, layer).__name__ == f"liverplan.{layer}"
