"""VTK observer callbacks of the scene logic that neither keep it alive nor run on nodes
that are leaving their scene."""

from __future__ import annotations

import gc
import threading
import weakref

__all__ = ["weak_callback", "being_removed", "RestartingTimer"]

#: Threads in which Python's cyclic collector is running (gc.callbacks).
_collecting: set[int] = set()


def _on_collection(phase: str, info: dict) -> None:
    if phase == "start":
        _collecting.add(threading.get_ident())
    else:
        _collecting.discard(threading.get_ident())


gc.callbacks.append(_on_collection)


def weak_callback(logic, method: str, *args):
    """A VTK observer callback that does not keep the logic alive: a scene holding a callback
    that holds the logic (which holds the scene) is a cycle Python's collector cannot free
    safely through VTK.

    Events fired while the collector runs come from scenes and nodes it is destroying; the
    callback ignores them without touching the caller or the scene, which may be half
    destroyed (asking such a node for its scene crashed the test process).
    """
    ref = weakref.ref(logic)

    def callback(caller, event):
        if threading.get_ident() in _collecting:
            return
        target = ref()
        if target is None or (method != "_forget" and being_removed(caller, target.scene)):
            return
        getattr(target, method)(*args)

    return callback


def being_removed(node, scene) -> bool:
    """True for events of a node leaving its scene (removed, scene closed or deleted)."""
    return node.GetScene() is not scene or scene.IsClosing() or scene.IsBatchProcessing()


class RestartingTimer:
    """``schedule(delay_ms, callback)`` of the scene logic in Slicer: one single-shot Qt
    timer that every call restarts, so only the callback of the last edit of a drag runs."""

    def __init__(self):
        self.callback = None
        self.timer = None  # made on first use: the logic is also used without Qt

    def __call__(self, delay_ms, callback):
        if self.timer is None:
            import qt  # Slicer's PythonQt; only when a timer is needed

            self.timer = qt.QTimer()
            self.timer.setSingleShot(True)
            self.timer.connect("timeout()", self._fire)
        self.callback = callback
        self.timer.start(delay_ms)

    def _fire(self):
        callback, self.callback = self.callback, None
        if callback is not None:
            callback()
