"""Load ``LiverResectionPlanning.py`` the way Slicer does, with Slicer's own Python framework.

Slicer's ``parameterNodeWrapper`` package and ``ScriptedLoadableModule.py`` (unmodified files
of Slicer v5.10.0 and v5.12.3, in ``../shared/slicer-python/<version>/`` beside the repository,
as CI has it, or beside a folder holding the repository) are loaded on top of the slicer-core wheel's ``slicer`` package (MRML, Markups,
Segmentations): as ``slicer.parameterNodeWrapper`` and ``slicer.ScriptedLoadableModule``, then
the module file itself as the module ``LiverResectionPlanning``.

Stand-ins, and only these: Qt and CTK do not exist here, so ``qt`` and ``ctk`` are modules
whose every attribute is an empty widget class made on first use (:class:`StandInWidget`), the
framework's ``slicer.qMRML...`` / ``slicer.qSlicer...`` widget classes are such classes too, and
``slicer.app`` is a stand-in of the Qt application that only processes no events.
``slicer.i18n`` (``tr``, ``translate``) returns the text untranslated, as Slicer does without
a translation. The parameter node, the scene, the Logic and the module's test are real.

:func:`unload` removes all of it from ``sys.modules`` and from ``slicer`` so the next version
loads clean. ``LIVERRESECTIONPLANNING_MODULE_FILE`` points the loader at another copy of the
module file (to run the suite against an older module).
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MODULE_FILE = ROOT / "LiverResectionPlanning" / "LiverResectionPlanning.py"
# ``../shared`` beside the repository (as CI has it); a checkout one folder further down
# finds it beside its parent folder.
SHARED = next(
    (folder / "shared" / "slicer-python" for folder in ROOT.parents if (folder / "shared" / "slicer-python").is_dir()),
    ROOT.parent / "shared" / "slicer-python",
)
VERSIONS = ("v5.10.0", "v5.12.3")
_LOADED = ("MRMLCorePython", "qt", "ctk", "slicer.i18n", "slicer.ScriptedLoadableModule", "LiverResectionPlanning")
_SLICER_ATTRIBUTES = ("i18n", "parameterNodeWrapper", "ScriptedLoadableModule", "mrmlScene", "app", "selfTests")


class StandInWidget:
    """A Qt/CTK widget class stand-in: accepts any arguments, does nothing."""

    def __init__(self, *args, **kwargs):
        self.args = args


class _StandInModule(types.ModuleType):
    """``qt`` or ``ctk``: every public attribute is an empty widget class (made once)."""

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        cls = type(name, (StandInWidget,), {})
        setattr(self, name, cls)
        return cls


class StandInApplication:
    """``slicer.app``: the self-test's ``delayDisplay`` asks it to process events; signal
    connections (``connect``) are recorded in ``connections``."""

    def __init__(self):
        self.connections = []

    def connect(self, signal, slot):
        self.connections.append((signal, slot))

    def processEvents(self):
        pass

    def testingEnabled(self):
        return True


def framework_folder(version: str) -> Path | None:
    """The folder holding Slicer's ``slicer/`` framework files of ``version``, or None."""
    folder = SHARED / version / "slicer"
    needed = (folder / "parameterNodeWrapper" / "__init__.py", folder / "ScriptedLoadableModule.py")
    return folder if all(path.is_file() for path in needed) else None


def module_file() -> Path:
    return Path(os.environ.get("LIVERRESECTIONPLANNING_MODULE_FILE") or MODULE_FILE)


def _load(name: str, path: Path, *, package: bool = False) -> types.ModuleType:
    locations = [str(path.parent)] if package else None
    spec = importlib.util.spec_from_file_location(name, path, submodule_search_locations=locations)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def load(version: str, scene) -> types.ModuleType:
    """Slicer's framework of ``version`` on slicer-core, ``slicer.mrmlScene = scene``, and the
    module file loaded on it; returns the module."""
    import slicer

    unload()
    folder = framework_folder(version)
    if folder is None:
        raise FileNotFoundError(f"Slicer's framework files of {version} are not in {SHARED}")
    sys.modules["MRMLCorePython"] = importlib.import_module("slicer_core.MRMLCore")  # Slicer's name for it
    sys.modules["qt"] = _StandInModule("qt")
    sys.modules["ctk"] = _StandInModule("ctk")
    i18n = types.ModuleType("slicer.i18n")
    i18n.tr = lambda text: text
    i18n.translate = lambda context, text: text
    sys.modules["slicer.i18n"] = slicer.i18n = i18n
    slicer.mrmlScene = scene
    slicer.app = StandInApplication()
    for name in _widget_classes(folder):
        setattr(slicer, name, type(name, (StandInWidget,), {}))
        _STAND_IN_WIDGETS.add(name)
    slicer.parameterNodeWrapper = _load(
        "slicer.parameterNodeWrapper", folder / "parameterNodeWrapper" / "__init__.py", package=True
    )
    slicer.ScriptedLoadableModule = _load("slicer.ScriptedLoadableModule", folder / "ScriptedLoadableModule.py")
    return _load("LiverResectionPlanning", module_file())


_STAND_IN_WIDGETS: set[str] = set()


def _widget_classes(folder: Path) -> set[str]:
    """Names of the ``slicer.q...`` (Qt widget) classes the framework files use."""
    files = [*(folder / "parameterNodeWrapper").glob("*.py"), folder / "ScriptedLoadableModule.py"]
    return {name for path in files for name in re.findall(r"slicer\.(q[A-Z]\w*)", path.read_text(encoding="utf-8"))}


def unload() -> None:
    """Remove the framework, the stand-ins and the module from ``sys.modules`` and ``slicer``."""
    for name in list(sys.modules):
        if name in _LOADED or name.startswith("slicer.parameterNodeWrapper"):
            del sys.modules[name]
    slicer = sys.modules.get("slicer")
    for attribute in (*_SLICER_ATTRIBUTES, *_STAND_IN_WIDGETS):
        if slicer is not None and attribute in vars(slicer):
            delattr(slicer, attribute)
