"""Shared fixtures: phantoms and the real patient data (LIVERPLAN_DATA)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest


def data_folder() -> Path | None:
    """The real data folder, or None when LIVERPLAN_DATA is unset or missing."""
    value = os.environ.get("LIVERPLAN_DATA")
    if not value:
        return None
    path = Path(value)
    return path if path.is_dir() else None


@pytest.fixture(scope="session")
def case_a_dir() -> Path:
    """Folder of the real liver-case-a, or a visible skip."""
    folder = data_folder()
    if folder is None:
        pytest.skip("LIVERPLAN_DATA is not set (point it at shared/data to run real-data tests)")
    case_dir = folder / "liver-case-a"
    if not (case_dir / "liver.vtk").is_file():
        pytest.skip(f"{case_dir}/liver.vtk is missing")
    return case_dir


@pytest.fixture(scope="session")
def case_a(case_a_dir):
    """The real liver-case-a read by liverplan.cases.layouts.read_case."""
    from liverplan.cases.layouts import read_case

    return read_case(case_a_dir)


def pytest_configure(config):
    """The OpenGL probe's answer goes to a folder of the test run's own, not the user's cache
    (unless LIVERPLAN_CACHE_DIR says where); removed at the end."""
    if not os.environ.get("LIVERPLAN_CACHE_DIR"):
        import tempfile

        config._liverplan_cache_dir = tempfile.mkdtemp(prefix="liverplan-test-cache-")
        os.environ["LIVERPLAN_CACHE_DIR"] = config._liverplan_cache_dir


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    """Keep pytest's status for :func:`pytest_unconfigure`, which ends the process with it."""
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(tryfirst=True)
def pytest_unconfigure(config):
    """Remove the test run's cache folder, then end the process with pytest's status once
    everything is reported, skipping finalisation.

    At interpreter shutdown, VTK and MRML objects that Python still holds (scenes, observers,
    locators kept by earlier tests, and the session's own references, freed as pytest's
    main returns) are destroyed in no defined order, which can crash after every result has
    been reported and turn a passing run into a segfault. The results are final here (the
    summary is printed at session finish), and this runs before the other plugins'
    unconfigure hooks: pytest's own collects garbage there (for unraisable exceptions),
    which is where test runs crashed after their summary. LIVERPLAN_TEST_FINALISE=1 keeps
    the normal shutdown (to look for such a crash).
    """
    folder = getattr(config, "_liverplan_cache_dir", None)
    if folder:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)
        os.environ.pop("LIVERPLAN_CACHE_DIR", None)
    if os.environ.get("LIVERPLAN_TEST_FINALISE") == "1" or not _EXIT_STATUS:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[-1])
