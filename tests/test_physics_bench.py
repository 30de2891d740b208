"""The independent physics bench (issue 13): Mitsuba 3 renders in tests/data/physics, read by
:mod:`napari_skinps.validation.bench`. The tests never render (CI has no Mitsuba); they check the committed
renders against their own exact truth (the mesh is the height field) and the physical facts they must show.
Numbers measured on the committed renders are in benchmarks/physics/README.md.
"""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.validation.bench import (
    BENCH_FOLDER,
    BenchError,
    bench_scenes,
    load_bench_scene,
)
from napari_skinps.validation.metrics import angular_error_deg

CH = ("red", "green", "blue")
FAMILIES = ("cross", "forehead", "cheek")
LAMBERT = {"lambert_dark": 0, "lambert_skin": 1, "lambert_pale": 2}  # increasing albedo in every channel


@functools.cache
def _scenes() -> tuple:
    assert BENCH_FOLDER is not None, "tests/data/physics is missing from the checkout"
    return tuple(bench_scenes(BENCH_FOLDER, polarised=False))


def _by(material):
    return [s for s in _scenes() if s.material == material]


@functools.cache
def _reconstructed(name):
    s = next(x for x in _scenes() if x.name == name)
    rec = reconstruct(s.acquisition())
    return {c: (s.score(rec[c].height), rec[c]) for c in CH}


def _ratios(s) -> np.ndarray:
    return np.array([_reconstructed(s.name)[c][0].depth_ratio for c in CH])


def test_every_scene_is_complete_in_the_agreed_frame_and_units():
    scenes = _scenes()
    assert len(scenes) >= 45
    for s in scenes:
        m = s.meta
        L, H, W, C = s.images.shape
        assert s.name == f"{m['family']}-{m['material']}-{m['n_lights']}L-{m['seed']}"
        assert C == 3 and L == m["n_lights"] and (H, W) == s.height_mm.shape == s.mask.shape
        assert np.isfinite(s.images).all() and s.images.min() >= 0
        assert np.allclose(np.linalg.norm(s.lights, axis=1), 1, atol=1e-6)
        assert np.allclose(np.degrees(np.arccos(s.lights[:, 2])), m["light_slant_deg"], atol=1e-3)
        assert np.allclose(np.linalg.norm(s.normals, axis=-1), 1, atol=2e-3) and s.normals[..., 2].min() > 0.7
        # units: a 10.24 mm patch; the deepest point is the deepest groove (mm) within the texture's RMS
        assert s.pixel_size_mm == pytest.approx(m["pixel_size_mm"]) and H * s.pixel_size_mm == pytest.approx(10.24)
        deepest = -float(s.height_mm.min())
        assert deepest <= max(m["groove_depths_mm"]) + 5 * m["texture_rms_mm"] + 1e-6
        assert deepest >= 0.8 * max(m["groove_depths_mm"])
        assert all(0.05 - 1e-9 <= d <= 0.4 + 1e-9 for d in m["groove_depths_mm"])
        assert all(0.2 - 1e-9 <= w <= 1.5 + 1e-9 for w in m["groove_widths_mm"])
        # frame: the true normals are those of the true height (x right, y up = row decreasing): each slope of the
        # normals correlates with the height's central difference (measured ≥ 0.84; a flipped axis gives < 0),
        # mean angle ≤ 3.1° (the kinks of the V grooves; the cheek texture under the 0.16 mm subsurface pixels)
        gy, gx = np.gradient(s.height_mm.astype(np.float64), s.pixel_size_mm)
        nx, ny, nz = np.moveaxis(s.normals[s.mask], -1, 0)
        assert np.corrcoef(gx[s.mask], -nx / nz)[0, 1] > 0.8 and np.corrcoef(-gy[s.mask], -ny / nz)[0, 1] > 0.8
        n = np.stack([-gx, gy, np.ones_like(gx)], -1)
        assert np.nanmean(angular_error_deg(n / np.linalg.norm(n, axis=-1, keepdims=True), s.normals, s.mask)) < 3.5
        assert np.array_equal(s.wrinkles, s.wrinkle_labels > 0) and s.wrinkles[s.mask].any()
        assert s.wrinkle_labels.max() <= len(m["grooves"])
        assert m["split"] in ("train", "test") and m["spp"] > 0 and m["variant"] and m["mitsuba_version"]
        acq = s.acquisition()
        assert acq.channels == CH and acq.n_lights == L and acq.pixel_size_mm == s.pixel_size_mm


def test_each_family_and_material_has_train_and_held_out_test_scenes():
    groups = {}
    for s in _scenes():
        groups.setdefault((s.family, s.material), set()).add(s.split)
    assert {f for f, _ in groups} == set(FAMILIES)
    assert {m for _, m in groups} >= {*LAMBERT, "lambert_direct", "roughplastic", "sss_skin1", "sss_skin2"}
    assert all(v == {"train", "test"} for v in groups.values()), groups
    # the held-out scenes are other geometries: no test scene shares a seed with a train scene of its group
    for (fam, mat) in groups:
        seeds = {sp: {s.meta["seed"] for s in _scenes() if (s.family, s.material, s.split) == (fam, mat, sp)}
                 for sp in ("train", "test")}
        assert not seeds["train"] & seeds["test"]
    assert sum(s.path.stat().st_size for s in _scenes()) < 18e6


def test_loader_errors_and_filters(tmp_path):
    with pytest.raises(BenchError, match="does not exist"):
        load_bench_scene(tmp_path / "nope.npz")
    s = _scenes()[0]
    np.savez(tmp_path / "bad.npz", images=s.images, meta=np.array(json.dumps(s.meta)))
    with pytest.raises(BenchError, match="lacks the key"):
        load_bench_scene(tmp_path / "bad.npz")
    with pytest.raises(BenchError, match="not available"):
        s.acquisition("crossed")
    cross = bench_scenes(family="cross", split="test")
    assert cross and all(x.family == "cross" and x.split == "test" for x in cross)
    sss = bench_scenes(material="sss_skin2")
    assert sss and all("subsurface" in x.components for x in sss)
    # images = subsurface + the glossy layer, which adds light (never removes it)
    assert all((x.images >= x.components["subsurface"] - 1e-3).all() for x in sss)


def test_score_is_exact_on_the_truth_and_on_a_half_depth_copy():
    s = _by("lambert_direct")[0]
    exact = s.score(s.height_mm + 0.3)  # the offset is removed
    assert exact.depth_ratio == pytest.approx(1.0) and exact.height_rms_mm < 1e-6
    half = s.score(0.5 * s.height_mm)
    assert half.depth_ratio == pytest.approx(0.5, abs=1e-6)


def test_lambertian_renders_without_interreflection_give_the_true_normals_and_albedo():
    """Least-squares PS is exact for a Lambertian surface lit directly (no shadows by design): the renders must
    reproduce the true normals up to Monte-Carlo noise (measured 0.10–0.21° mean) and the albedo exactly."""
    scenes = _by("lambert_direct")
    assert len(scenes) == 6
    for s in scenes:
        for c, albedo in zip(CH, s.meta["albedo"]):
            rec = _reconstructed(s.name)[c][1]
            assert np.nanmean(angular_error_deg(rec.normals, s.normals, s.mask)) < 0.35, (s.name, c)
            assert np.median(rec.albedo[s.mask]) == pytest.approx(albedo, rel=2e-3)


def test_interreflection_makes_every_channel_too_shallow_and_red_worst():
    """One-bounce interreflection grows with albedo: every channel comes out shallower than the same geometry
    lit directly, red (highest albedo) most; across the three albedo sets the depth ratio falls with albedo."""
    direct = {(s.family, s.meta["seed"]): _ratios(s) for s in _by("lambert_direct")}
    by_geometry = {}
    for mat in LAMBERT:
        for s in _by(mat):
            r = _ratios(s)
            assert r[0] < r[1] < r[2], (s.name, r)
            key = (s.family, s.meta["seed"])
            if key in direct:
                assert (r < direct[key] - 0.005).all(), (s.name, r, direct[key])
            if s.meta["n_lights"] == 4:
                by_geometry.setdefault(key, []).extend(zip(s.meta["albedo"], r))
    assert len(by_geometry) == 6
    for key, pairs in by_geometry.items():
        a, r = np.array(pairs).T
        assert _spearman(a, r) < -0.9, (key, pairs)


def test_a_glossy_coating_makes_wrinkles_too_deep_most_in_the_darkest_channel():
    """The coating's white specular lobe brightens each wall most under the light it faces, so PS reads the walls
    steeper, and it weighs most against the weakest diffuse light (blue, albedo .3): every channel deeper than
    the matte render of the same geometry (measured ≥ 0.21 more), blue most."""
    matte = {(s.family, s.meta["seed"]): _ratios(s) for s in _by("lambert_skin") if s.meta["n_lights"] == 4}
    scenes = _by("roughplastic")
    assert len(scenes) == 6
    for s in scenes:
        r = _ratios(s)
        assert r[0] < r[1] < r[2], (s.name, r)
        assert (r > matte[(s.family, s.meta["seed"])] + 0.1).all(), (s.name, r)


def test_subsurface_depth_ratio_falls_with_the_diffusion_length():
    """Subsurface light blurs the relief over the channel's diffusion length (red ≫ green > blue for skin):
    every channel is far too shallow, and on the resolved grooves (cross, forehead: ≥ 0.44 mm wide) the depth
    ratio is ordered against the diffusion length in every scene and across the two published parameter sets.
    The cheek furrows (0.2–0.43 mm) span 1–3 of the 0.16 mm subsurface pixels: their ratios (0.25–0.57) are
    too noisy to order."""
    by_geometry = {}
    for mat in ("sss_skin1", "sss_skin2"):
        for s in _by(mat):
            r = _ratios(s)
            assert (r < 0.75).all(), (s.name, r)
            if s.family == "cheek":
                continue
            ld = np.array(s.meta["diffusion_length_mm"])
            assert list(np.argsort(r)) == list(np.argsort(-ld)), (s.name, r, ld)
            by_geometry.setdefault((s.family, s.meta["seed"]), []).extend(zip(ld, r))
    assert len(by_geometry) == 4
    for key, pairs in by_geometry.items():
        ld, r = np.array(pairs).T
        assert _spearman(ld, r) < -0.7, (key, pairs)


def _spearman(a, b) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])
