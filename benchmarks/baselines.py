"""Earlier versions of liverplan, for benchmarks that time today's code beside a baseline
in the same process, on the same inputs (never in tests).

:func:`package_at` reads the whole package of a commit from git, whatever its layout, so
its modules import each other as they did then; use its modules by their ``lp.<name>``
names (``package_at("d007f09").volumetry``), which every layout has.
"""

from __future__ import annotations

import atexit
import importlib.util
import io as bytes_io
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def package_at(commit: str):
    """The ``liverplan`` package as of ``commit``, imported as ``liverplan_<commit>``."""
    name = f"liverplan_{commit}"
    if name in sys.modules:
        return sys.modules[name]
    archive = subprocess.run(
        ["git", "archive", commit, "LiverResectionPlanning/liverplan"],
        cwd=ROOT,
        check=True,
        capture_output=True,
    ).stdout
    folder = Path(tempfile.mkdtemp(prefix=f"liverplan-{commit}-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)  # submodules import lazily: keep it until exit
    with tarfile.open(fileobj=bytes_io.BytesIO(archive)) as handle:
        handle.extractall(folder, filter="data")
    package_dir = folder / "LiverResectionPlanning" / "liverplan"
    spec = importlib.util.spec_from_file_location(
        name, package_dir / "__init__.py", submodule_search_locations=[str(package_dir)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
