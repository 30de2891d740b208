"""The curated top-level API (``import napari_skinps as sk``): every advertised name resolves, importing the package
stays light, and the README's library example gives the analytic truth back."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import napari_skinps as sk

from analytic import sphere_acquisition


@pytest.mark.parametrize("name", sk.__all__)
def test_every_advertised_name_resolves(name):
    assert getattr(sk, name) is not None
    assert name in dir(sk)


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'reconstruct_everything'"):
        sk.reconstruct_everything  # noqa: B018


def test_import_is_light():
    code = ("import sys, napari_skinps; print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'scipy', 'cv2', 'skimage', 'tifffile', 'napari', 'qtpy', 'matplotlib', 'pyvista'}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]", res.stdout


def test_every_error_class_derives_from_skinps_error():
    import importlib
    import pkgutil

    found = []
    for info in pkgutil.walk_packages(sk.__path__, prefix="napari_skinps."):
        if info.name.startswith("napari_skinps._widgets"):
            continue
        mod = importlib.import_module(info.name)
        for obj in vars(mod).values():
            if (isinstance(obj, type) and issubclass(obj, Exception) and not issubclass(obj, Warning)
                    and obj.__module__ == mod.__name__):
                found.append(obj)
                assert issubclass(obj, sk.SkinpsError), f"{obj.__module__}.{obj.__qualname__}"
    assert len(found) >= 25  # one per stage at least: the walk really found the package's errors


def test_reconstruct_through_the_api_recovers_an_analytic_sphere(tmp_path):
    acq = sphere_acquisition((64, 80))
    rec = sk.reconstruct(acq, channels="all")
    gt = acq.ground_truth
    for ch in acq.channels:
        n = rec[ch].normals[gt.mask]
        cos = np.clip(np.sum(n * gt.normals[gt.mask], axis=-1), -1, 1)
        assert np.degrees(np.arccos(cos)).mean() < 0.5, ch  # 16-bit Lambertian images: quantisation only
    out = sk.write_reconstruction(rec, tmp_path / "out")
    saved = sk.read_reconstruction(out)
    assert saved.pixel_size_mm == pytest.approx(0.1)
    assert set(saved.heights) == set(acq.channels)


def test_readme_library_example_runs_on_the_real_ball(shared_data, tmp_path, monkeypatch):
    """The README's library block, run as written (from a folder beside ``../shared``), on DiLiGenT ball."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"## Library\n+```python\n(.*?)```", readme, re.S).group(1)
    work = tmp_path / "project"
    work.mkdir()
    (tmp_path / "shared").symlink_to(shared_data.resolve().parent)
    monkeypatch.chdir(work)
    ns: dict = {}
    exec(compile(block, "README.md", "exec"), ns)  # noqa: S102 - the documented example itself
    errors = ns["sk"].evaluate(ns["rec"])
    for ch in ("red", "green", "blue"):
        # DiLiGenT's least-squares baseline is 4.10°; robust PS over 96 lights must beat it clearly
        assert errors[ch]["mean_angular_error_deg"] < 2.5, (ch, errors[ch])
    assert ns["saved"].pixel_size_mm is None or ns["saved"].pixel_size_mm > 0
    assert set(ns["saved"].heights) == {"red", "green", "blue"}
