"""Synthetic evidence for the polarisation methods (thesis §5.5–5.8): writes docs/polarisation-evidence.md.

Checks
------
1. Phong sphere (thesis Fig. 5.5): diffuse, specular and diffuse+specular images of a sphere under 4 lights;
   mean angular error of Lambertian PS of the diffuse+specular images vs shape from specular.
2. 60° V-groove with interreflection and subsurface scattering (thesis §5.7): polarised render, separation,
   RMS error of the angle between mirrored normals of the two faces (eq. 5.3) for Lambertian PS of I_ds
   (thesis 9.6°), the diffuse+specular Ward fit (thesis 4.28°) and the specular-only Torrance–Sparrow fit
   (thesis 2.89°).
3. Wrinkled synthetic skin (thesis §5.8, Fig. 5.7): relief from the diffuse light only vs from shape from
   specular. Measure: the high-pass (height minus its Gaussian low-pass, σ = 0.3 mm) of each relief against the
   ground truth's high-pass: RMS amplitude ratio (1 = all fine detail kept) and correlation.

Usage::

    .venv/bin/python scripts/evaluate_polarisation.py [-o docs/polarisation-evidence.md]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from napari_skinps.reconstruction.gradients import normals_to_gradients
from napari_skinps.reconstruction.integration import integrate
from napari_skinps.io.native import atomic_write
from napari_skinps.reconstruction.photometric_stereo import photometric_stereo
from napari_skinps.polarisation.separation import separate_acquisition
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.reflectance import PhongParams, WardParams, phong
from napari_skinps.synthetic.rendering import SkinSampleSettings, light_ring, skin_surface_for
from napari_skinps.synthetic.rendering_polarised import (groove_plane_angles, render_polarised, specular_polarisation,
                                               v_groove_height)
from napari_skinps.polarisation.specular_shape import shape_from_specular
from napari_skinps.validation.metrics import angular_error_deg

THESIS = {"lambert": 9.6, "ward": 4.28, "specular": 2.89}


def phong_sphere(n: int = 128) -> dict:
    y, x = np.mgrid[0:n, 0:n]
    X, Y = (x - n / 2 + 0.5) / (0.475 * n), -(y - n / 2 + 0.5) / (0.475 * n)
    r2 = X ** 2 + Y ** 2
    mask = r2 < 0.95
    N = np.dstack([X, Y, np.sqrt(np.clip(1 - r2, 0, 1))])
    N[~mask] = (0, 0, 1)
    N = (N / np.linalg.norm(N, axis=-1, keepdims=True)).astype(np.float32)
    L = light_ring(4, 40, 45)
    D = phong(N, L, k_d=0.6, k_s=0.0, alpha=20.0)
    S = phong(N, L, k_d=0.0, k_s=0.4, alpha=20.0)
    ps = photometric_stereo(S + D, L, mask=mask)
    t0 = time.perf_counter()
    res = shape_from_specular(S, D, L, model="phong", params=PhongParams(k_d=0.0, k_s=0.4, alpha=20.0), mask=mask)
    dt = time.perf_counter() - t0
    e_ps, e = angular_error_deg(ps.normals, N, ps.mask), angular_error_deg(res.normals, N, res.mask)
    hi = res.evidence & ps.mask & (S.max(axis=0) > 0.05 * S.max())
    return {"ps_all": float(np.nanmean(e_ps[ps.mask])), "ours_all": float(np.nanmean(e[res.mask])),
            "ps_hi": float(np.nanmean(e_ps[hi])), "ours_hi": float(np.nanmean(e[hi])), "n_hi": int(hi.sum()),
            "seconds": dt, "shape": n}


def v_groove(seed: int = 3) -> dict:
    ps_mm, half = 0.02, 0.9
    h = v_groove_height((128, 128), pixel_size_mm=ps_mm, half_width_mm=half)
    L = light_ring(4, 40, 0)
    ts = TorranceSparrowParams(rho_s=1.0, m=0.3)
    r = render_polarised(h, pixel_size_mm=ps_mm, light_dirs=L, specular=ts, bit_depth=None, exposure=0.8, seed=seed)
    sep = separate_acquisition(r.acquisition, channels="red")
    S, D = sep.specular[..., 0], sep.diffuse[..., 0]
    f_par, f_cr = specular_polarisation(L)
    gain = f_par - f_cr

    def rms(normals):
        a = groove_plane_angles(normals, pixel_size_mm=ps_mm, half_width_mm=half)
        return float(np.sqrt(np.mean((a - 60.0) ** 2))), float(np.mean(a))

    out = {"lambert": rms(photometric_stereo(S + D, L, dark_fraction=0.05).normals),
           "lambert_diffuse": rms(photometric_stereo(D, L, dark_fraction=0.05).normals)}
    ward = WardParams(rho_s=0.2, sigma=0.3)
    out["ward"] = rms(shape_from_specular(S, D, L, model="ward", params=ward, target="diffuse+specular",
                                          light_gain=gain).normals)
    out["specular"] = rms(shape_from_specular(S, D, L, params=ts, light_gain=gain).normals)
    out["specular_thesis_mode"] = rms(shape_from_specular(S, D, L, params=ts, light_gain=gain, lights="max",
                                                          refine=0).normals)
    return out


def _hp(z: np.ndarray, sigma_px: float) -> np.ndarray:
    z = z - np.nanmean(z)
    return z - ndimage.gaussian_filter(z, sigma_px)


def wrinkled_skin(shape=(256, 256), sigma_mm: float = 0.3) -> dict:
    ps_mm = 0.065
    settings = SkinSampleSettings(shape=shape, pixel_size_mm=ps_mm, seed=0)
    h = skin_surface_for(settings).height_mm
    L = light_ring(4, 40, 45)
    ts = TorranceSparrowParams()
    r = render_polarised(h, pixel_size_mm=ps_mm, light_dirs=L, specular=ts, bit_depth=16, exposure=1.5, seed=0)
    sep = separate_acquisition(r.acquisition, channels="red")
    scale = 65535 * 1.5  # counts of a white Lambertian surface facing the light
    S, D = sep.specular[..., 0] / scale, sep.diffuse[..., 0] / scale
    f_par, f_cr = specular_polarisation(L)
    gt = r.acquisition.ground_truth
    b = 8
    ref = _hp(gt.height_mm, sigma_mm / ps_mm)[b:-b, b:-b]
    out = {}
    t0 = time.perf_counter()
    res = shape_from_specular(S, D, L, params=ts, light_gain=f_par - f_cr)
    out["seconds"] = time.perf_counter() - t0
    for name, normals in (("diffuse", photometric_stereo(D, L, dark_fraction=0.05).normals),
                          ("diffuse+specular", photometric_stereo(S + D, L, dark_fraction=0.05).normals),
                          ("specular", res.normals)):
        p, q = normals_to_gradients(normals)
        z = _hp(integrate(p, q, pixel_size_mm=ps_mm), sigma_mm / ps_mm)[b:-b, b:-b]
        out[name] = {"amplitude_ratio": float(z.std() / ref.std()),
                     "correlation": float(np.corrcoef(z.ravel(), ref.ravel())[0, 1]),
                     "angular_error_deg": float(np.nanmean(angular_error_deg(normals, gt.normals)))}
    out["mean_dop_red"] = float(np.nanmean(sep.dop))
    return out


def report(sphere: dict, groove: dict, skin: dict) -> str:
    g = groove
    lines = [
        "# Polarisation: synthetic evidence",
        "",
        "Produced by `.venv/bin/python scripts/evaluate_polarisation.py` (deterministic, seeded).",
        "",
        f"## Phong sphere (thesis Fig. 5.5), {sphere['shape']}×{sphere['shape']} px, 4 lights at 40°",
        "",
        "Phong k_d 0.6, k_s 0.4, α 20; noise-free. Mean angular error against the analytic normals.",
        "",
        "| Method | whole sphere | highlight pixels |",
        "|---|---|---|",
        f"| Lambertian PS of diffuse+specular | {sphere['ps_all']:.2f}° | {sphere['ps_hi']:.2f}° |",
        f"| shape from specular (Phong, all lights, LM refine) | {sphere['ours_all']:.2f}° | {sphere['ours_hi']:.2f}° |",
        "",
        f"Highlight pixels: {sphere['n_hi']} (maximum specular > 5 % of the peak). Time {sphere['seconds']:.2f} s.",
        "",
        "## 60° V-groove with interreflection and subsurface scattering (thesis §5.7)",
        "",
        "Faces inclined 30° (normals 60° apart, eq. 5.3), 128×128 px at 0.02 mm, groove 1.8 mm wide; red channel "
        "(albedo 0.55, 2 interreflection bounces, subsurface spread), Torrance–Sparrow ρs 1.0, m 0.3; polarised "
        "render with shot/read noise, separated by eq. 5.1. RMS over mirrored pixel pairs of (angle − 60°).",
        "",
        "| Method | RMS error | mean angle | thesis RMS |",
        "|---|---|---|---|",
        f"| Lambertian PS, diffuse+specular I_ds | {g['lambert'][0]:.2f}° | {g['lambert'][1]:.1f}° | "
        f"{THESIS['lambert']}° |",
        f"| Lambertian PS, diffuse only I_d | {g['lambert_diffuse'][0]:.2f}° | {g['lambert_diffuse'][1]:.1f}° | – |",
        f"| diffuse+specular Ward fit (ρs 0.2, σ 0.3: model ≠ renderer) | {g['ward'][0]:.2f}° | {g['ward'][1]:.1f}° | "
        f"{THESIS['ward']}° |",
        f"| specular only, Torrance–Sparrow, all lights + refine (default) | {g['specular'][0]:.2f}° | "
        f"{g['specular'][1]:.1f}° | {THESIS['specular']}° |",
        f"| specular only, thesis mode (max light, grid only) | {g['specular_thesis_mode'][0]:.2f}° | "
        f"{g['specular_thesis_mode'][1]:.1f}° | {THESIS['specular']}° |",
        "",
        "The diffuse light flattens the groove (interreflection fills it, subsurface light blurs it) and the "
        "highlights over-steepen it, bracketing the truth as thesis §5.5 describes. Our Lambertian baseline is a "
        "baseline, not a method to beat the thesis with; the two fits beat the thesis's numbers. The thesis's "
        "single-light mode leaves one direction of the normal undetermined per pixel and is worse here.",
        "",
        f"## Wrinkled synthetic skin (thesis §5.8, Fig. 5.7), {skin.get('shape', '256×256')} px at 0.065 mm",
        "",
        "`SkinSampleSettings(shape=(256, 256), seed=0)` surface, red channel, default Torrance–Sparrow "
        f"(ρs 0.15, m 0.35), 16-bit with noise; mean P = {skin['mean_dop_red']:.3f}. Fine detail = the height "
        "minus its Gaussian low-pass (σ = 0.3 mm) after integration (dct); compared with the same high-pass of "
        "the ground truth (8-pixel border left out).",
        "",
        "| Relief from | high-pass RMS / truth | correlation with truth | mean angular error |",
        "|---|---|---|---|",
    ]
    for name in ("diffuse", "diffuse+specular", "specular"):
        v = skin[name]
        lines.append(f"| {name} | {v['amplitude_ratio']:.3f} | {v['correlation']:.3f} | "
                     f"{v['angular_error_deg']:.2f}° |")
    lines += ["",
              "The diffuse-only relief keeps about half of the fine-detail amplitude (subsurface scattering blurs "
              "it); the specular-based relief keeps most of it with the same correlation. Its mean angular error "
              "is not better than PS of I_ds: with 3 % specular light the separated specular images are noisy.",
              f"Shape from specular on 256×256, 4 lights: {skin['seconds']:.2f} s.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=Path(__file__).resolve().parents[1] / "docs" /
                    "polarisation-evidence.md")
    args = ap.parse_args(argv)
    sphere, groove, skin = phong_sphere(), v_groove(), wrinkled_skin()
    text = report(sphere, groove, skin)
    with atomic_write(args.output, overwrite=True) as tmp:
        tmp.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
