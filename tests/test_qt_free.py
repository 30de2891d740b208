"""Computation modules import no GUI toolkit: the one Qt-free import test (STYLE.md rule 1).

Every module of the package is found by :func:`pkgutil.walk_packages`, so a new module is covered without editing
this file. Exempt: ``_widgets`` (the Qt docks), except its Qt-free worker bodies (``_widgets/*_jobs``). One child
interpreter imports them all with an import hook that records which package module first imports a forbidden
top-level package, so a failure names the culprit and its line.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import napari_skinps

FORBIDDEN = ("qtpy", "PyQt5", "PyQt6", "PySide2", "PySide6", "napari", "magicgui", "matplotlib", "pyvista",
             "pyvistaqt", "vtk", "vtkmodules")
#: Modules allowed one of them (none today: the report figures are drawn with OpenCV).
ALLOWED: dict[str, set[str]] = {}

ALL = sorted(m.name for m in pkgutil.walk_packages(napari_skinps.__path__, "napari_skinps."))
# allowed modules last: once they have imported e.g. matplotlib, a later offender would go unseen
CORE = sorted(["napari_skinps", *(m for m in ALL if not m.startswith("napari_skinps._widgets")
                                  or m.rpartition(".")[2].endswith("_jobs"))], key=lambda m: (m in ALLOWED, m))

# The child: a meta-path finder that never finds anything, only notes the innermost napari_skinps frame that asks
# for a forbidden top-level package (the frame's module name is the importer).
CHILD = r"""
import importlib, json, sys
FORBIDDEN, MODULES, ALLOWED = json.loads(sys.argv[1])

class Spy:
    def __init__(self):
        self.seen = []
    def find_spec(self, name, path=None, target=None):
        if name in FORBIDDEN:
            frame = sys._getframe(1)
            while frame and not frame.f_globals.get("__name__", "").startswith("napari_skinps"):
                frame = frame.f_back
            who = frame.f_globals["__name__"] if frame else self.current
            if name not in ALLOWED.get(who, ()):
                line = f"{frame.f_code.co_filename}:{frame.f_lineno}" if frame else "?"
                self.seen.append([self.current, who, name, line])
        return None

spy = Spy()
sys.meta_path.insert(0, spy)
for spy.current in MODULES:
    importlib.import_module(spy.current)
print(json.dumps(spy.seen))
"""


def test_discovery_covers_every_stage():
    stages = {m.split(".")[1] for m in CORE if m.count(".") >= 1}
    assert {"io", "calibration", "reconstruction", "interreflection", "wrinkles", "roughness", "validation",
            "polarisation", "reflectance", "synthetic", "hardware", "cli", "_napari"} <= stages
    assert "napari_skinps._widgets._jobs" in CORE and "napari_skinps._widgets.reconstruction" not in CORE


def test_computation_modules_import_no_gui():
    res = subprocess.run([sys.executable, "-c", CHILD, json.dumps([FORBIDDEN, CORE, {k: sorted(v) for k, v in
                                                                                    ALLOWED.items()}])],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    offences = json.loads(res.stdout.strip().splitlines()[-1])
    assert offences == [], "\n".join(f"importing {mod}: {who} imports {name} ({line})"
                                     for mod, who, name, line in offences)
