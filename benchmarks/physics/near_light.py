"""Near-light (LED) scenes of the physics bench (issue 18), rendered by Mitsuba 3: independent evidence.

Usage (from the checkout; needs the ``physics`` extra)::

    nice -n 10 python benchmarks/physics/near_light.py            # tests/data/physics/near/near-{40,80}mm.npz

Scene: the project's curved, wrinkled 20 mm skin patch (``synthetic.near_light.curved_wrinkled_patch``: form
radii 40 / 80 mm, 2 wrinkles) as a Mitsuba mesh (the mesh IS the height field, 2 flat triangles per cell of
pixel/2, :mod:`geometry`'s ``HeightField``: exact truth from the face normals), orthographic camera looking down
−z (:mod:`scenes`' ``sensor_dict``), Lambertian albedo .6/.4/.3 (R/G/B), direct light only (``path``,
``max_depth`` 2: cast shadows, no interreflection), 4 Mitsuba ``point`` emitters at 40 mm and at 80 mm from the
patch centre, slant 40°, azimuths 0/90/180/270°. ``point`` is isotropic, so these LEDs have µ = 0 (a ``spot``
emitter's smooth falloff is not the cosine-power profile of the model, and an area emitter is not a point; the
emission profile is checked on our own renderer only). Intensity ``π d²``: a white Lambertian at the patch centre
facing the LED has radiance 1.

Written in the bench format (:func:`render.write_scene`, loadable by ``napari_skinps.validation.bench
.load_bench_scene``) but in the sub-folder ``tests/data/physics/near/`` so that the directional bench's scene
lists (``bench_scenes``) do not include them; ``meta["leds_mm"]`` holds the emitter positions.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from geometry import HeightField  # noqa: E402
from render import OUT, set_variant, write_scene  # noqa: E402
from scenes import ALBEDOS, make_shapes, scene_dict  # noqa: E402

NEAR_OUT = OUT / "near"
FIELD_MM, VIEW_PX, MARGIN_PX, SUBDIV = 20.0, 160, 8, 2
DISTANCES_MM, SLANT_DEG, N_LEDS, SPP, SEED = (40.0, 80.0), 40.0, 4, 256, 18
MATERIAL = "lambert_direct"  # scenes.MATERIALS: diffuse .6/.4/.3, max_depth 2


def curved_patch() -> HeightField:
    """The curved wrinkled patch on the mesh's vertex grid (heights zero-mean over the view's pixel centres)."""
    from napari_skinps.synthetic.near_light import curved_wrinkled_patch

    ps = FIELD_MM / VIEW_PX
    n = SUBDIV * (VIEW_PX + 2 * MARGIN_PX) + 1
    z = curved_wrinkled_patch(n, field_mm=n * ps / SUBDIV, seed=3).astype(np.float64)
    hf = HeightField(z, ps, VIEW_PX, MARGIN_PX, SUBDIV, np.zeros(z.shape, np.int16), "near_curved", SEED)
    z -= hf.truth()["height_mm"].mean()  # the working plane = the view's mean height (the solver's convention)
    return HeightField(z, ps, VIEW_PX, MARGIN_PX, SUBDIV, hf.labels, "near_curved", SEED,
                       extra={"form_radius_mm": [40.0, 80.0], "n_wrinkles": 2, "source":
                              "napari_skinps.synthetic.near_light.curved_wrinkled_patch(seed=3) on the vertex grid"})


def led_positions(distance_mm: float) -> np.ndarray:
    az = np.deg2rad(360.0 * np.arange(N_LEDS) / N_LEDS)
    s = np.deg2rad(SLANT_DEG)
    return distance_mm * np.stack([np.sin(s) * np.cos(az), np.sin(s) * np.sin(az), np.full(N_LEDS, np.cos(s))], 1)


def render_distance(hf: HeightField, distance_mm: float, variant: str) -> Path:
    import mitsuba as mi

    shapes = make_shapes(hf, MATERIAL)
    pos = led_positions(distance_mm)
    t0 = time.perf_counter()
    seeds = [int(1000 * distance_mm) + k for k in range(N_LEDS)]
    images = []
    for p, s in zip(pos, seeds):
        emitter = {"type": "point", "position": p.tolist(),
                   "intensity": {"type": "rgb", "value": [float(np.pi * distance_mm ** 2)] * 3}}
        scene = scene_dict(hf, MATERIAL, (0, 0, 1), spp=SPP, shapes=shapes, emitter=emitter)
        images.append(np.asarray(mi.render(mi.load_dict(scene), spp=SPP, seed=s), np.float32)[..., :3])
    meta = {"material": MATERIAL, "albedo": list(ALBEDOS["skin"]), "max_depth": 2, "split": "near",
            "leds_mm": pos.tolist(), "led_emitter": "mitsuba point (isotropic, mu = 0)",
            "led_intensity": f"pi * {distance_mm:g}^2 per channel", "distance_mm": distance_mm,
            "light_slant_deg": SLANT_DEG, "spp": SPP, "render_seeds": seeds, "mitsuba_version": mi.__version__,
            "variant": variant, "render_seconds": round(time.perf_counter() - t0, 1),
            "radiance_unit": "a white Lambertian at the centre facing the LED has radiance 1"}
    dirs = pos / np.linalg.norm(pos, axis=1, keepdims=True)  # what a directional reconstruction assumes
    return write_scene(NEAR_OUT / f"near-{distance_mm:g}mm.npz", hf, np.stack(images), dirs, meta)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variant", default=None)
    a = ap.parse_args(argv)
    variant = set_variant(a.variant)
    hf = curved_patch()
    for d in DISTANCES_MM:
        render_distance(hf, d, variant)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
