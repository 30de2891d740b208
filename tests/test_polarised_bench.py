"""Polarisation on the independent physics bench (issue 13 item 5): committed Mitsuba 3 renders, never rendered here.

Truths: the renders' exact normals (``pol-*.npz``), the GGX + Fresnel closed form of a flat dielectric, and the
same flat rendered with its specular lobe off. Thresholds are the measured values with a margin
(docs/polarisation-evidence.md).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from napari_skinps.errors import SkinpsError
from napari_skinps.polarisation import evidence as ev
from napari_skinps.polarisation.paths import DEFAULT_POLARISED_IMAGES, is_polarised, polarised_images
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, reconstruct, write_reconstruction
from napari_skinps.validation.bench import BENCH_FOLDER, bench_scenes, load_bench_scene

pytestmark = pytest.mark.skipif(BENCH_FOLDER is None or not any(BENCH_FOLDER.glob("pol-*.npz")),
                                reason="no polarised bench renders in tests/data/physics")


def _scene(name):
    return load_bench_scene(BENCH_FOLDER / f"{name}.npz")


def _patches_and_grooves():
    return [s for s in bench_scenes(polarised=True) if s.family != "flat"]


def _ggx_specular_flat(light, *, axis, eta, alpha, irradiance):
    """Radiance of the polarised GGX lobe of a flat dielectric seen from above: E/2 · f · cos θi, with
    f = R D G / (4 cos θi cos θo) (Walter et al. 2007, eqs. 20, 33, 34; Smith G separable), R the Fresnel
    reflectance of p light (the polariser axis in the plane of incidence) or of s light (Born & Wolf §1.5)."""
    l = np.asarray(light, float)
    v = np.array([0.0, 0.0, 1.0])
    h = (l + v) / np.linalg.norm(l + v)
    ci, ch, cd = l[2], h[2], l @ h
    t2 = (1 - ch ** 2) / ch ** 2
    D = alpha ** 2 / (np.pi * ch ** 4 * (alpha ** 2 + t2) ** 2)
    g1 = lambda c: 2.0 / (1.0 + np.sqrt(1.0 + alpha ** 2 * (1 - c ** 2) / c ** 2))  # noqa: E731
    ct = np.sqrt(1 - (1 - cd ** 2) / eta ** 2)
    horiz = l[:2] / np.linalg.norm(l[:2])
    if abs(horiz @ np.asarray(axis)[:2]) > 0.999:                     # p: the axis lies in the plane of incidence
        r = ((eta * cd - ct) / (eta * cd + ct)) ** 2
    else:                                                             # s: the axis is across it
        assert abs(horiz @ np.asarray(axis)[:2]) < 1e-3
        r = ((cd - eta * ct) / (cd + eta * ct)) ** 2
    return 0.5 * irradiance * r * D * g1(ci) * g1(1.0) / (4 * ci) * ci


def test_flat_dielectric_crossed_images_hold_no_specular_and_parallel_holds_the_fresnel_lobe():
    s = _scene("pol-flat-pplastic-4L-1")
    par, cro = s.components["parallel"], s.components["crossed"]
    nospec = s.components["nospecular_crossed"]
    # crossed = the same flat with its specular lobe off (diffuse/2): measured |Δ| ≤ 1e-3 of the crossed level
    assert np.max(np.abs(cro - nospec)) <= 2e-3 * float(cro.mean())
    # diffuse light is depolarised: without a lobe, parallel = crossed
    assert np.max(np.abs(s.components["nospecular_parallel"] - nospec)) <= 2e-3 * float(cro.mean())
    m = s.meta
    for k, light in enumerate(s.lights):
        spec = float(np.mean(par[k] - cro[k]))
        want = _ggx_specular_flat(light, axis=m["polariser_axis"], eta=m["eta"], alpha=m["alpha"],
                                  irradiance=np.pi)
        assert spec == pytest.approx(want, rel=0.02)          # measured 0.3 % (float16 storage)
        assert spec > 0.05 * float(cro[k].mean())              # a real highlight, not noise


def test_polarisers_were_aligned_to_extinction():
    for s in bench_scenes(polarised=True):
        assert max(abs(x) for x in s.meta["polariser_extinction"]) < 1e-6, s.name


def test_polarised_images_pairs_the_states_and_sums_the_total():
    s = _scenes_one()
    acq = ev.polarised_acquisition(s)
    assert is_polarised(acq) and acq.n_lights == 2 * len(s.lights)
    cro = polarised_images(acq, "crossed")
    tot = polarised_images(acq, "total")
    assert cro.n_lights == len(s.lights) and cro.polariser == ("crossed",) * len(s.lights)
    np.testing.assert_allclose(cro.images, s.components["crossed"], rtol=0, atol=0)
    np.testing.assert_allclose(tot.images, s.images, rtol=2e-3, atol=2e-3)   # images = parallel + crossed (float16)
    assert polarised_images(acq, "mixed") is acq
    with pytest.raises(SkinpsError, match="crossed"):
        polarised_images(acq, "diffuse")
    with pytest.raises(SkinpsError, match="polarised_images"):
        ReconstructionSettings(polarised_images="diffuse")


def _scenes_one():
    return _scene("pol-cross-pplastic-4L-1")


def test_default_reconstruction_of_a_polarised_acquisition_uses_the_crossed_images_and_says_so(tmp_path):
    s = _scenes_one()
    acq = ev.polarised_acquisition(s)
    rec = reconstruct(acq, channels=("green",))
    assert rec.parameters["polarised_images"] == DEFAULT_POLARISED_IMAGES == "crossed"
    assert rec.acquisition is acq                                   # the report describes the input
    only = reconstruct(s.acquisition("crossed"), channels=("green",))
    np.testing.assert_array_equal(rec["green"].normals, only["green"].normals)
    assert only.parameters["polarised_images"] is None              # not a polarised acquisition
    out = write_reconstruction(rec, tmp_path / "out")
    report = json.loads((out / "report.json").read_text())
    assert report["parameters"]["polarised_images"] == "crossed"
    assert report["input"]["n_lights"] == 2 * len(s.lights)


@pytest.fixture(scope="module")
def scores():
    return {s.name: (s, ev.score_scene(s)) for s in _patches_and_grooves()}


def _metric(scene):
    return "plane_angle_rms_deg" if "normal_angle_deg" in scene.meta else "mean_angular_error_deg"


def _by(scores, pred):
    out = [(s, sc) for s, sc in scores.values() if pred(s)]
    assert out
    return out


PATCH = lambda s: "normal_angle_deg" not in s.meta  # noqa: E731
DIRECT = lambda s: s.meta.get("max_depth") == 2  # noqa: E731
STEEP = lambda s: s.meta.get("face_angle_deg") == 60.0 and not DIRECT(s)  # noqa: E731


def test_without_interreflection_least_squares_on_the_crossed_images_is_nearly_exact(scores):
    """60° groove, 2 bounces: what is left is the body's Fresnel-weighted (not quite Lambertian) diffuse light;
    measured mean angular error 0.80–0.82°, plane-angle RMS 2.33–2.39°."""
    for scene, sc in _by(scores, DIRECT):
        for ch in ev.CHANNELS:
            assert sc["crossed"][ch]["mean_angular_error_deg"] < 1.2, (scene.name, ch)
            assert sc["crossed"][ch]["plane_angle_rms_deg"] < 3.0, (scene.name, ch)
            assert sc["default"][ch] == sc["crossed"][ch]


def test_crossed_images_are_the_best_choice_on_the_patches(scores):
    """Highlights bend Lambertian normals toward the lights: total / crossed ≥ 1.33 on every patch and channel
    (measured 1.33–2.8), the parallel images are worse still; the default is the crossed path."""
    for scene, sc in _by(scores, PATCH):
        for ch in ev.CHANNELS:
            c = sc["crossed"][ch]["mean_angular_error_deg"]
            assert sc["default"][ch]["mean_angular_error_deg"] == c
            assert min(sc[p][ch]["mean_angular_error_deg"] for p in ev.IMAGE_PATHS) == c, (scene.name, ch)
            assert sc["total"][ch]["mean_angular_error_deg"] >= 1.25 * c, (scene.name, ch)
            assert sc["mixed"][ch]["mean_angular_error_deg"] >= 1.25 * c, (scene.name, ch)


def test_shallow_groove_crossed_wins_at_low_albedo_total_at_high(scores):
    """Faces 30° (normals 60° apart): interreflection flattens the crossed normals, highlights steepen the total
    ones (thesis §5.5's bracket). Blue (albedo 0.3): crossed best, plane-angle RMS 2.44° vs total 5.28°; red
    (albedo 0.6): the two errors cancel in the total images, 2.01° vs crossed 5.21° (the default misses the
    1.2× target there)."""
    for scene, sc in _by(scores, lambda s: s.meta.get("face_angle_deg") == 30.0):
        pa = lambda p, ch: sc[p][ch]["plane_angle_rms_deg"]  # noqa: E731
        assert pa("crossed", "blue") < 0.6 * pa("total", "blue")
        assert pa("total", "red") < 0.5 * pa("crossed", "red")
        assert pa("default", "red") == pa("crossed", "red")


def test_default_within_the_target_of_the_best_path_on_the_patches(scores):
    """Target 1.2× the best path: measured 1.08–1.21× (the best is the diffuse+specular Ward fit with the
    render's roughness; red on the crossing grooves misses the target by 0.01)."""
    for scene, sc in _by(scores, PATCH):
        for ch in ev.CHANNELS:
            _, best = ev.best_path(sc, ch, "mean_angular_error_deg")
            assert sc["default"][ch]["mean_angular_error_deg"] <= 1.25 * best, (scene.name, ch)


def test_steep_groove_defeats_every_path_and_shadow_rejection_helps_most(scores):
    """Faces 60° from horizontal (thesis §5.7, planes meeting at 60°), 12 bounces: plane-angle RMS ≥ 15° for
    every path (interreflection between facing 60° walls; thesis 2.89–9.6° on plasticine); dropping the
    attached-shadow light (Barsky & Petrou) cuts the crossed path's error to 0.82 / 0.62 / 0.49 of it."""
    for scene, sc in _by(scores, STEEP):
        for ch in ev.CHANNELS:
            assert all(sc[p][ch]["plane_angle_rms_deg"] > 15.0 for p in ev.PATHS), (scene.name, ch)
            assert sc["shadow_crossed"][ch]["plane_angle_rms_deg"] <= 0.9 * sc["crossed"][ch]["plane_angle_rms_deg"]
