"""Render the polarised scenes of the physics bench (issue 13 item 5) into ``tests/data/physics/pol-*.npz``.

Usage (from the checkout, Mitsuba 3 with libLLVM: ``llvm_ad_mono_polarized``)::

    python benchmarks/physics/polarised.py --all          # every polarised scene (regenerated from the seeds)
    python benchmarks/physics/polarised.py --list
    python benchmarks/physics/polarised.py pol-flat-pplastic-4L-1 ...

Scenes (``SCENES``): parallel and crossed images per light of

- ``flat``: the Fresnel check — a flat dielectric; also rendered with the specular lobe off
  (``images_nospecular_parallel`` / ``_crossed``): a crossed image without specular equals it;
- ``groove60planes``, ``groove60normals``: thesis §5.7's 60° V groove in both readings — planes meeting at 60°
  (faces 60° from horizontal, normals 120° apart) and planes whose normals are 60° apart (faces 30°); 6 mm wide,
  along y, lights at azimuths 0/90/180/270° (along and across the groove) so each 60° face keeps 3 lit lights;
- ``cross``, ``forehead``, ``cheek``: the wrinkled patches of :mod:`geometry` (4 lights at 40°, azimuth 45°+).

Material ``pplastic`` (see :mod:`pol_scene`): skin index 1.4 (Donner & Jensen 2006), GGX roughness 0.3, a
depolarising diffuse body of albedo red 0.6 / green 0.4 / blue 0.3 (the bench's skin set), interreflection
(12 bounces). Each light's polariser is aligned on a flat black dielectric (crossed extinction in ``meta``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from geometry import Groove, HeightField, make_heightfield  # noqa: E402
from pol_scene import (IRRADIANCE, VARIANT, calibrate_light_polariser, common_axis, pplastic,  # noqa: E402
                       render_polarised, set_variant)
from render import write_scene  # noqa: E402
from scenes import ALBEDOS, ETA_SOURCE, SKIN_ETA, light_dirs  # noqa: E402

OUT = Path(__file__).resolve().parents[2] / "tests" / "data" / "physics"
ALPHA = 0.3
MAX_DEPTH = 12

#: name → (family, seed, n_lights, slant, azimuth0, spp, split, view_px); "direct" = no interreflection
#: (2 bounces: the check that PS of the crossed images is exact without it)
SCENES = {
    "pol-flat-pplastic-4L-1": ("flat", 1, 4, 40.0, 45.0, 16, "train", 32),
    "pol-groove60planes-pplastic_direct-4L-1": ("groove60planes", 1, 4, 40.0, 0.0, 32, "train", 128),
    "pol-groove60planes-pplastic-4L-1": ("groove60planes", 1, 4, 40.0, 0.0, 128, "train", 128),
    "pol-groove60normals-pplastic-4L-1": ("groove60normals", 1, 4, 40.0, 0.0, 64, "test", 128),
    "pol-cross-pplastic-4L-1": ("cross", 1, 4, 40.0, 45.0, 64, "train", 128),
    "pol-forehead-pplastic-4L-2": ("forehead", 2, 4, 40.0, 45.0, 64, "test", 128),
    "pol-cheek-pplastic-4L-2": ("cheek", 2, 4, 40.0, 45.0, 64, "test", 128),
}
#: Face angle from horizontal of each groove reading (degrees) and the true angle between the faces' normals.
GROOVES = {"groove60planes": 60.0, "groove60normals": 30.0}
GROOVE_WIDTH_MM = 6.0


def groove_heightfield(family: str, *, pixel_size_mm=0.08, view_px=128, margin_px=16, subdiv=2) -> HeightField:
    """A symmetric V groove along y, centred on the view, faces at :data:`GROOVES` ``[family]`` from horizontal."""
    face = GROOVES[family]
    g = Groove("V", 0.5 * GROOVE_WIDTH_MM * float(np.tan(np.radians(face))), GROOVE_WIDTH_MM, 90.0, 0.0)
    n = subdiv * (view_px + 2 * margin_px) + 1
    hf = HeightField(np.zeros((n, n)), pixel_size_mm, view_px, margin_px, subdiv, np.zeros((n, n), np.int16),
                     family, 1)
    x, y = hf.vertex_xy()
    labels = g.core(x, y).astype(np.int16)
    return HeightField(g.height(x, y), pixel_size_mm, view_px, margin_px, subdiv, labels, family, 1, (g,), 0.0,
                       {"face_angle_deg": face, "normal_angle_deg": 2 * face,
                        "interior_angle_deg": 180.0 - 2 * face})


def _heightfield(family, seed, view_px):
    if family == "flat":
        n = 2 * (view_px + 8) + 1
        return HeightField(np.zeros((n, n)), 0.08, view_px, 4, 2, np.zeros((n, n), np.int16), "flat", seed)
    if family in GROOVES:
        return groove_heightfield(family, view_px=view_px)
    return make_heightfield(family, seed, view_px=view_px, margin_px=16)


def render(name: str, out: Path = OUT) -> Path:
    import mitsuba as mi

    family, seed, n_lights, slant, az0, spp, split, view_px = SCENES[name]
    max_depth = 2 if "_direct" in name else MAX_DEPTH
    set_variant()
    hf = _heightfield(family, seed, view_px)
    lights = light_dirs(n_lights, slant, az0)
    t0 = time.perf_counter()
    axis = common_axis(lights)
    cal = [calibrate_light_polariser(l, axis) for l in lights]
    bsdfs = [pplastic(a, eta=SKIN_ETA, alpha=ALPHA) for a in ALBEDOS["skin"]]
    imgs = render_polarised(hf, lights, bsdfs, spp=spp, max_depth=max_depth, seed=100 * seed,
                            thetas=[c[0] for c in cal])
    extra = {}
    if family == "flat":
        off = [{**b, "specular_reflectance": 0.0} for b in bsdfs]
        ns = render_polarised(hf, lights, off, spp=spp, max_depth=max_depth, seed=100 * seed + 7,
                              thetas=[c[0] for c in cal])
        extra = {f"nospecular_{k}": v for k, v in ns.items()}
    seconds = time.perf_counter() - t0
    meta = {"material": name.split("-")[2], "kind": "pplastic", "albedo": list(ALBEDOS["skin"]), "eta": SKIN_ETA,
            "eta_source": ETA_SOURCE, "alpha": ALPHA, "distribution": "ggx", "max_depth": max_depth,
            "n_lights": n_lights, "light_slant_deg": slant,
            "light_azimuths_deg": (az0 + 360.0 * np.arange(n_lights) / n_lights).tolist(), "spp": spp,
            "seed": seed, "split": split, "mitsuba_version": mi.__version__, "variant": VARIANT,
            "integrator": "volpath", "render_seconds": round(seconds, 1),
            "polariser": "ideal linear polariser sheet per light aligned (on a flat black dielectric) to one rig "
                         "axis, horizontal along the first light's azimuth; analyser sheet under the camera: "
                         "parallel transmits that axis, crossed the perpendicular one",
            "polariser_axis": [round(float(v), 6) for v in axis],
            "polariser_theta_deg": [round(c[0], 6) for c in cal],
            "polariser_extinction": [float(c[1]) for c in cal],
            "radiance_unit": f"irradiance {IRRADIANCE:.6g} per light before its polariser (a white Lambertian "
                             "facing an unpolarised light would have radiance 1); images = parallel + crossed"}
    par, cro = imgs["parallel"], imgs["crossed"]
    return write_scene(out / f"{name}.npz", hf, par + cro, lights, meta, {"parallel": par, "crossed": cro, **extra})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help="scene names (see --list)")
    ap.add_argument("--all", action="store_true")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    if a.list:
        print("\n".join(SCENES))
        return 0
    for n in (list(SCENES) if a.all else a.names):
        render(n, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
