"""The npe2 manifest: valid, discoverable through the entry point, and every command importable."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from npe2 import PluginManifest

EXPECTED_COMMANDS = {
    "napari-skinps.get_reader",
    "napari-skinps.write_acquisition",
    "napari-skinps.write_height",
    "napari-skinps.sample_skin_forehead",
    "napari-skinps.reconstruction_widget",
}


@pytest.fixture(scope="module")
def manifest() -> PluginManifest:
    return PluginManifest.from_distribution("napari-skinps")


def test_manifest_is_found_through_the_entry_point(manifest):
    assert manifest.name == "napari-skinps"
    assert EXPECTED_COMMANDS <= {c.id for c in manifest.contributions.commands}


def test_npe2_validate_with_imports():
    npe2 = shutil.which("npe2")
    cmd = [npe2] if npe2 else [sys.executable, "-m", "npe2"]
    out = subprocess.run([*cmd, "validate", "napari-skinps", "--imports"], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "valid" in out.stdout


def test_every_python_name_resolves(manifest):
    for command in manifest.contributions.commands:
        assert callable(_resolve(command.python_name)), command.id


def _resolve(python_name: str):
    import importlib

    module, _, attr = python_name.partition(":")
    return getattr(importlib.import_module(module), attr)


def test_contributions(manifest):
    c = manifest.contributions
    (reader,) = c.readers
    assert "*.skinps.tif" in reader.filename_patterns and reader.accepts_directories
    writers = {w.command: w for w in c.writers}
    assert writers["napari-skinps.write_acquisition"].filename_extensions == [".skinps.tif"]
    assert ".tif" in writers["napari-skinps.write_height"].filename_extensions
    assert [s.display_name for s in c.sample_data] == ["Synthetic skin patch (forehead)",
                                                       "ColorChecker chart photograph (calibration)",
                                                       "Polarised skin capture (parallel + crossed)",
                                                       "Pigmented skin (melanin and haemoglobin maps known)"]
    assert [w.display_name for w in c.widgets][0] == "Reconstruction"
    assert {w.command for w in c.widgets} <= {cmd.id for cmd in c.commands}


def test_manifest_file_is_package_data():
    import napari_skinps

    assert (Path(napari_skinps.__file__).parent / "napari.yaml").is_file()
