"""The OpenGL probe's answer kept on disk: reused across processes, renewed when what it
depends on changes, never kept when the probe fails. Every test points the cache at its own
temporary folder (LIVERPLAN_CACHE_DIR) and checks nothing is written elsewhere."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from liverplan import opengl


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("LIVERPLAN_CACHE_DIR", str(folder))
    monkeypatch.delenv("LIVERPLAN_OPENGL", raising=False)
    monkeypatch.delenv("LIVERPLAN_OPENGL_CACHE", raising=False)
    # The process's own answer is what the disk cache stands in for: start without it.
    monkeypatch.setattr(opengl, "_backend_cache", {})
    return folder


@pytest.fixture
def probes(monkeypatch):
    """Count the real probe's runs (each is a subprocess)."""
    calls = []
    real = opengl._probe

    def counted(candidate, timeout_s):
        calls.append(candidate)
        return real(candidate, timeout_s)

    monkeypatch.setattr(opengl, "_probe", counted)
    return calls


def _library(tmp_path, text="x"):
    path = tmp_path / "libEGL.so.test"
    path.write_text(text)
    return path


def test_cache_file_lives_in_the_given_folder(cache_dir):
    assert opengl._cache_file() == cache_dir / "opengl-probe.json"


def test_stored_answer_is_read_back(cache_dir, tmp_path):
    library = _library(tmp_path)
    opengl._store_backend("vtkEGLRenderWindow", [str(library)])
    assert opengl._cached_backend() == "vtkEGLRenderWindow"
    entries = json.loads((cache_dir / "opengl-probe.json").read_text())
    assert list(entries) == [opengl._cache_key()]
    assert sorted(p.name for p in cache_dir.iterdir()) == ["opengl-probe.json"]  # no temporary file left


def test_changed_or_removed_library_invalidates(cache_dir, tmp_path):
    library = _library(tmp_path)
    opengl._store_backend("vtkEGLRenderWindow", [str(library)])
    library.write_text("a longer file: another build of the library")
    assert opengl._cached_backend() is None
    opengl._store_backend("vtkEGLRenderWindow", [str(library)])
    assert opengl._cached_backend() == "vtkEGLRenderWindow"
    library.unlink()
    assert opengl._cached_backend() is None


def test_another_key_does_not_see_the_entry(cache_dir, tmp_path, monkeypatch):
    opengl._store_backend("vtkOSOpenGLRenderWindow", [str(_library(tmp_path))])
    # A window class chosen by the user, another VTK or another Python: another key.
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    assert opengl._cached_backend() is None
    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW")
    assert opengl._cached_backend() == "vtkOSOpenGLRenderWindow"
    key = opengl._cache_key()
    for part in (opengl.vtkVersion.GetVTKVersion(), sys.executable, opengl._PROBE_VERSION):
        assert part in key


@pytest.mark.parametrize(
    "content",
    ["not json", "[]", json.dumps({"KEY": "vtkEGLRenderWindow"}), json.dumps({"KEY": {"backend": "rm -rf /"}}),
     json.dumps({"KEY": {"backend": "vtkEGLRenderWindow", "libraries": "none"}})],
)
def test_damaged_cache_is_ignored(cache_dir, content):
    cache_dir.mkdir()
    (cache_dir / "opengl-probe.json").write_text(content.replace("KEY", opengl._cache_key().replace("\\", "\\\\")))
    assert opengl._cached_backend() is None


def test_probe_runs_once_then_the_disk_answers(cache_dir, probes):
    first = opengl.opengl_backend()
    if first is None:
        pytest.skip("no OpenGL library renders offscreen here")
    assert len(probes) >= 1
    stored = json.loads((cache_dir / "opengl-probe.json").read_text())[opengl._cache_key()]
    assert stored["backend"] == first and stored["libraries"]
    # A new process: the per-process answer is gone, the disk's is used without a probe.
    opengl._backend_cache.clear()
    count = len(probes)
    assert opengl.opengl_backend() == first
    assert len(probes) == count
    # refresh probes again whatever the disk says.
    assert opengl.opengl_backend(refresh=True) == first
    assert len(probes) > count


def test_a_new_process_reuses_the_answer(cache_dir):
    """Across real processes: the second finds the first's answer and runs no probe."""
    code = (
        "import liverplan.outputs.opengl as g, json; calls = []; real = g._probe\n"
        "g._probe = lambda *a: calls.append(a) or real(*a)\n"
        "print(json.dumps([g.opengl_backend(), len(calls)]))"
    )
    environment = dict(os.environ, LIVERPLAN_CACHE_DIR=str(cache_dir))
    environment.pop("LIVERPLAN_OPENGL", None)
    runs = [json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environment,
                                      check=True).stdout.splitlines()[-1]) for _ in range(2)]
    if runs[0][0] is None:
        pytest.skip("no OpenGL library renders offscreen here")
    assert runs[0][1] >= 1
    assert runs[1] == [runs[0][0], 0]


def test_failed_probe_is_not_kept(cache_dir, probes, monkeypatch):
    monkeypatch.setattr(opengl, "_candidates", lambda: ["vtkNoSuchRenderWindow"])
    assert opengl.opengl_backend() is None
    assert probes == ["vtkNoSuchRenderWindow"]
    assert not cache_dir.exists()


def test_cache_off_keeps_nothing_on_disk(cache_dir, monkeypatch):
    monkeypatch.setenv("LIVERPLAN_OPENGL_CACHE", "off")
    opengl.opengl_backend()
    assert not cache_dir.exists()


def test_override_needs_no_probe_and_no_cache(cache_dir, probes, monkeypatch):
    monkeypatch.setenv("LIVERPLAN_OPENGL", "none")
    assert opengl.opengl_backend() is None
    monkeypatch.setenv("LIVERPLAN_OPENGL", "vtkOSOpenGLRenderWindow")
    assert opengl.opengl_backend() == "vtkOSOpenGLRenderWindow"
    assert probes == [] and not cache_dir.exists()
