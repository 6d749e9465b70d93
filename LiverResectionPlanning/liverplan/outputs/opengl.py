"""Which OpenGL render window works offscreen here: probed once, kept per process and on disk.

Rendering needs an OpenGL library. A process that loads a missing or broken one can
crash rather than raise, so :func:`opengl_backend` first renders a tiny scene in a
subprocess, trying the window classes VTK offers (on Linux without a display: EGL, then
OSMesa), and caches the first that works; :mod:`liverplan.outputs.render` then uses that class.
The probe costs 1.5-2.5 s, so a working class is also kept on disk (``opengl-probe.json`` in
``$LIVERPLAN_CACHE_DIR``, else ``$XDG_CACHE_HOME/liverplan``, else ``~/.cache/liverplan``),
keyed by the VTK version, platform, Python (its executable and version), display and the
probe's own version, together with the OpenGL library
files the probe loaded: when one of them changes or disappears the probe runs again.
A failed probe is not kept (the next run, after installing a library, probes again).
``LIVERPLAN_OPENGL`` overrides it all: ``none`` (no renders), ``default``,
``vtkEGLRenderWindow`` or ``vtkOSOpenGLRenderWindow`` (used without probing);
``LIVERPLAN_OPENGL_CACHE=off`` keeps the probe's result in the process only.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import vtkmodules.vtkInteractionStyle  # noqa: F401  (its object-factory overrides)
import vtkmodules.vtkRenderingFreeType  # noqa: F401  (its object-factory overrides)
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (its object-factory overrides)
from vtkmodules.vtkCommonCore import vtkVersion
from vtkmodules.vtkRenderingCore import vtkRenderWindow

from ..errors import InputError

__all__ = ["opengl_available", "opengl_backend", "new_window"]

log = logging.getLogger(__name__)

_PROBE_MARK = "LIVERPLAN_OPENGL_OK"
# Renders a lit white sphere on black and checks pixels were written: a context that
# "succeeds" but draws nothing is no better than none.
_PROBE_SOURCE = f"""
import sys
import vtk
from vtkmodules import vtkRenderingOpenGL2 as gl
name = sys.argv[1]
window = vtk.vtkRenderWindow() if name == "default" else getattr(gl, name)()
window.SetOffScreenRendering(1)
window.SetSize(48, 48)
renderer = vtk.vtkRenderer()
renderer.SetBackground(0.0, 0.0, 0.0)
window.AddRenderer(renderer)
sphere = vtk.vtkSphereSource()
mapper = vtk.vtkPolyDataMapper()
mapper.SetInputConnection(sphere.GetOutputPort())
actor = vtk.vtkActor()
actor.SetMapper(mapper)
renderer.AddActor(actor)
window.Render()
grab = vtk.vtkWindowToImageFilter()
grab.SetInput(window)
grab.ReadFrontBufferOff()
grab.Update()
scalars = grab.GetOutput().GetPointData().GetScalars()
lit = max(scalars.GetRange(c)[1] for c in range(scalars.GetNumberOfComponents()))
name = window.GetClassName()
window.Finalize()
libraries = []
try:
    with open("/proc/self/maps") as maps:
        for line in maps:
            path = line.split()[-1]
            base = path.rsplit("/", 1)[-1]
            if path.startswith("/") and base.startswith(("libEGL", "libGL", "libOSMesa", "libgbm")):
                libraries.append(path)
except OSError:
    pass
if lit > 0:
    print("{_PROBE_MARK}", name, *sorted(set(libraries)))
"""

_backend_cache: dict[str, str | None] = {}
#: Part of the disk cache's key: a change of the probe (what it checks) makes old answers stale.
_PROBE_VERSION = "probe-2"


def _candidates() -> list[str]:
    if os.environ.get("VTK_DEFAULT_OPENGL_WINDOW"):
        # The user chose a window class: the default factory honours it.
        return ["default", "vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow"]
    if sys.platform.startswith("linux"):
        on_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        return (["default"] if on_display else []) + ["vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow"]
    return ["default"]


_WINDOW_CLASSES = ("default", "vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow")


def _is_window_class(name) -> bool:
    """A name the probe can report ("default" or a VTK render window class)."""
    return isinstance(name, str) and (name == "default" or re.fullmatch(r"vtk\w*RenderWindow", name) is not None)


def _probe(candidate: str, timeout_s: float) -> tuple[str, list[str]] | None:
    try:
        result = subprocess.run(
            [sys.executable, "-c", _PROBE_SOURCE, candidate],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
    except (OSError, subprocess.SubprocessError) as exc:
        log.info("OpenGL probe of %s failed: %s", candidate, exc)
        return None
    for line in result.stdout.splitlines():
        if line.startswith(_PROBE_MARK):
            words = line.split()
            return words[1], words[2:]
    log.info("OpenGL probe of %s failed (exit %s): %s", candidate, result.returncode, result.stderr[-500:])
    return None


def _cache_file() -> Path:
    folder = os.environ.get("LIVERPLAN_CACHE_DIR")
    if not folder:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        folder = os.path.join(base, "liverplan")
    return Path(folder) / "opengl-probe.json"


def _cache_key() -> str:
    """What the probe's answer depends on, besides the OpenGL library files."""
    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    parts = (
        vtkVersion.GetVTKVersion(), sys.platform, platform.machine(), sys.executable,
        f"display={display}", os.environ.get("VTK_DEFAULT_OPENGL_WINDOW", ""), platform.python_version(),
        _PROBE_VERSION,
    )
    return "|".join(parts)


def _file_stamps(paths) -> dict[str, list[float]]:
    stamps = {}
    for path in paths:
        try:
            info = os.stat(path)
        except OSError:
            continue
        stamps[path] = [info.st_size, info.st_mtime]
    return stamps


def _cached_backend() -> str | None:
    """The window class kept on disk for this key, if its libraries are unchanged."""
    try:
        entry = json.loads(_cache_file().read_text(encoding="utf-8")).get(_cache_key())
    except (OSError, ValueError, AttributeError):
        return None
    if not isinstance(entry, dict) or not _is_window_class(entry.get("backend")):
        return None
    libraries = entry.get("libraries")
    if not isinstance(libraries, dict) or _file_stamps(libraries) != libraries:
        return None
    return entry["backend"]


def _store_backend(backend: str, libraries: list[str]) -> None:
    path = _cache_file()
    try:
        try:
            entries = json.loads(path.read_text(encoding="utf-8"))
            entries = entries if isinstance(entries, dict) else {}
        except (OSError, ValueError):
            entries = {}
        entries[_cache_key()] = {"backend": backend, "libraries": _file_stamps(libraries)}
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        temporary.write_text(json.dumps(entries, indent=1), encoding="utf-8")
        os.replace(temporary, path)
    except OSError as exc:  # a read-only home only costs the next run a probe
        log.info("could not keep the OpenGL probe's result in %s: %s", path, exc)


def _overridden() -> tuple[bool, str | None]:
    value = os.environ.get("LIVERPLAN_OPENGL", "").strip()
    if not value:
        return False, None
    if value.lower() == "none":
        return True, None
    if not _is_window_class(value):
        raise InputError(
            f"LIVERPLAN_OPENGL={value!r}: use none, {', '.join(_WINDOW_CLASSES)}, or unset it to probe"
        )
    return True, value


def opengl_backend(*, refresh: bool = False, timeout_s: float = 60.0) -> str | None:
    """The VTK render window class that renders offscreen here, or None.

    ``LIVERPLAN_OPENGL`` decides when set (see the module docstring). Otherwise the result
    is kept per process and on disk (a working class only); without either, a tiny scene
    is rendered in a subprocess (a missing OpenGL library may crash the process that loads
    it). ``refresh=True`` probes again and renews the disk entry.
    """
    overridden, chosen = _overridden()
    if overridden:
        return chosen
    if refresh or "backend" not in _backend_cache:
        backend = None
        use_disk = os.environ.get("LIVERPLAN_OPENGL_CACHE", "").lower() not in ("off", "0", "no")
        application = getattr(sys.modules.get("slicer"), "app", None)
        if application is not None:
            # Inside the Slicer application the default window always renders.
            backend = "default"
        elif use_disk and not refresh and (backend := _cached_backend()) is not None:
            log.debug("OpenGL window class %s from %s", backend, _cache_file())
        else:
            for candidate in _candidates():
                found = _probe(candidate, timeout_s)
                if found is not None:
                    backend = found[0]
                    if use_disk:
                        _store_backend(*found)
                    break
        _backend_cache["backend"] = backend
    return _backend_cache["backend"]


def opengl_available(*, refresh: bool = False) -> bool:
    """True when offscreen OpenGL rendering works in this environment (cached probe)."""
    return opengl_backend(refresh=refresh) is not None


def new_window(backend: str) -> vtkRenderWindow:
    from vtkmodules import vtkRenderingOpenGL2 as opengl

    window_class = getattr(opengl, backend, None)
    return vtkRenderWindow() if backend == "default" or window_class is None else window_class()
