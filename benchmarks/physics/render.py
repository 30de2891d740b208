"""Render the physics bench (issue 13) with Mitsuba 3 into ``tests/data/physics/*.npz``.

Usage (from the checkout; needs the ``physics`` extra, ``pip install -e .[physics]``)::

    python benchmarks/physics/render.py --all            # every committed scene (regenerates them from seeds)
    python benchmarks/physics/render.py --fast           # the first small set only
    python benchmarks/physics/render.py cross-lambert_skin-4L-1 ...   # named scenes
    python benchmarks/physics/render.py --list

The variant is ``llvm_ad_rgb`` when Dr.Jit finds libLLVM (set ``DRJIT_LIBLLVM_PATH``, e.g. Debian's
``/usr/lib/x86_64-linux-gnu/libLLVM-19.so``; LLVM 15/16 fail on this Mitsuba), else ``scalar_rgb`` (same images
in distribution, ~20× slower); ``--variant`` forces one. Each scene records spp, seeds, variant and version in
``meta``. Format: ``benchmarks/physics/README.md``; loader: :mod:`napari_skinps.validation.bench`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from geometry import FAMILIES, make_heightfield
from scenes import MATERIALS, light_dirs, make_shapes, material_meta, scene_dict

OUT = Path(__file__).resolve().parents[2] / "tests" / "data" / "physics"
#: Border trimmed from ``mask`` (mm): integration boundary effects.
BORDER_MM = 0.32
#: Grid per material kind. Surface materials: 128² px of 0.08 mm, 1.3 mm of surface beyond the view.
#: Subsurface (≈ 12 renders of many-bounce transport per scene): 64² px of 0.16 mm over the same 10.24 mm,
#: mesh cells of 0.04 mm, 6 mm beyond the view (diffusion lengths up to ~4 mm in red).
GRID = {"lambert": {"margin_px": 16}, "roughplastic": {"margin_px": 16},
        "subsurface": {"pixel_size_mm": 0.16, "view_px": 64, "subdiv": 4, "margin_px": 38}}


def _spec(family, material, n_lights, seed, slant, split, spp):
    return {"family": family, "material": material, "n_lights": n_lights, "seed": seed, "slant_deg": slant,
            "split": split, "spp": spp}


def scene_name(s: dict) -> str:
    return f"{s['family']}-{s['material']}-{s['n_lights']}L-{s['seed']}"


def _specs() -> tuple[list[dict], list[dict]]:
    """(fast set, full set). Seed 1 = train (slant 40°); seeds 2 and 3 = test, held out: other geometry seeds
    of the family, slants 30° and 50° (seed 3 with 8 lights). Subsurface scenes: 4 lights only (~4–5 min each
    on this shared machine)."""
    fast = []
    for fam in FAMILIES:
        fast.append(_spec(fam, "lambert_direct", 4, 1, 40.0, "train", 64))
        fast.append(_spec(fam, "lambert_skin", 4, 1, 40.0, "train", 128))
    full = list(fast)
    for fam in FAMILIES:
        full.append(_spec(fam, "lambert_direct", 4, 2, 30.0, "test", 64))
        full.append(_spec(fam, "lambert_skin", 4, 2, 30.0, "test", 128))
        full.append(_spec(fam, "lambert_skin", 8, 3, 50.0, "test", 128))
        for mat in ("lambert_pale", "lambert_dark", "roughplastic"):
            full.append(_spec(fam, mat, 4, 1, 40.0, "train", 128))
            full.append(_spec(fam, mat, 4, 2, 30.0, "test", 128))
    for fam in FAMILIES:  # last: ~25× the render time of a surface scene
        for mat in ("sss_skin1", "sss_skin2"):
            full.append(_spec(fam, mat, 4, 1, 40.0, "train", 128))
            full.append(_spec(fam, mat, 4, 2, 30.0, "test", 128))
    return fast, full


def set_variant(requested: str | None = None) -> str:
    import mitsuba as mi

    for v in ([requested] if requested else ["llvm_ad_rgb", "scalar_rgb"]):
        try:
            mi.set_variant(v)
            if v.startswith("llvm"):  # libLLVM is loaded lazily: make it fail here, not mid-render
                import drjit as dr
                dr.eval(mi.Float(1.0) + 1.0)
            return v
        except Exception as exc:  # noqa: BLE001 (fall back to the next variant)
            print(f"variant {v} unavailable: {exc}", file=sys.stderr)
    raise SystemExit("no usable Mitsuba variant")


def _render(scene_d: dict, spp: int, seed: int) -> np.ndarray:
    import mitsuba as mi

    return np.asarray(mi.render(mi.load_dict(scene_d), spp=spp, seed=seed), dtype=np.float32)[..., :3]


def render_images(hf, spec: dict, lights: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, list]:
    """(images (L, H, W, 3), the subsurface part alone or None, render seeds) of one scene.

    Render seed of light k: ``1000·seed + 10·k + c`` with c the channel of a subsurface render (3: its gloss).
    """
    mat, spp = spec["material"], spec["spp"]
    base = 1000 * spec["seed"]
    if MATERIALS[mat][0] != "subsurface":
        shapes = make_shapes(hf, mat)
        seeds = [base + 10 * k for k in range(len(lights))]
        return np.stack([_render(scene_dict(hf, mat, light, spp=spp, shapes=shapes), spp, s)
                         for light, s in zip(lights, seeds)]), None, seeds
    sub = np.zeros((len(lights), hf.view_px, hf.view_px, 3), np.float32)
    for c in range(3):
        shapes = make_shapes(hf, mat, channel=c)
        for k, light in enumerate(lights):
            sub[k, ..., c] = _render(scene_dict(hf, mat, light, spp=spp, shapes=shapes), spp, base + 10 * k + c)[..., 0]
    shapes = make_shapes(hf, mat, gloss=True)
    gloss = np.stack([_render(scene_dict(hf, mat, light, spp=spp, shapes=shapes, gloss=True), spp, base + 10 * k + 3)
                      for k, light in enumerate(lights)])
    seeds = [[base + 10 * k + c for c in range(4)] for k in range(len(lights))]
    return sub + gloss, sub, seeds


def render_scene(spec: dict, variant: str, out: Path = OUT) -> Path:
    """Render one scene (every light) and write its npz; returns the path."""
    import mitsuba as mi

    kind = MATERIALS[spec["material"]][0]
    hf = make_heightfield(spec["family"], spec["seed"], **GRID[kind])
    lights = light_dirs(spec["n_lights"], spec["slant_deg"])
    t0 = time.perf_counter()
    images, subsurface, seeds = render_images(hf, spec, lights)
    seconds = time.perf_counter() - t0
    meta = {**material_meta(spec["material"]), "n_lights": spec["n_lights"], "light_slant_deg": spec["slant_deg"],
            "light_azimuths_deg": (45.0 + 360.0 * np.arange(len(lights)) / len(lights)).tolist(),
            "spp": spec["spp"], "seed": spec["seed"], "render_seeds": seeds, "split": spec["split"],
            "mitsuba_version": mi.__version__, "variant": variant, "render_seconds": round(seconds, 1),
            "radiance_unit": "irradiance pi per light: a white Lambertian facing the light has radiance 1"}
    comps = {} if subsurface is None else {"subsurface": subsurface}
    return write_scene(out / f"{scene_name(spec)}.npz", hf, images, lights, meta, comps)


def write_scene(path: Path, hf, images: np.ndarray, lights: np.ndarray, meta: dict,
                components: dict | None = None) -> Path:
    """Write one scene in the bench format (atomically): images and ``images_<name>`` components as float16,
    the truth of ``hf``, the mask (``BORDER_MM`` trimmed) and ``meta`` completed with the geometry's
    description. Shared by ``polarised.py`` (components ``parallel``, ``crossed``)."""
    truth = hf.truth()
    h = hf.view_px
    border = round(BORDER_MM / hf.pixel_size_mm)
    mask = np.zeros((h, h), bool)
    mask[border:h - border, border:h - border] = True
    meta = {**hf.describe(), **meta, "border_px": border,
            "truth": "height = mesh vertex at the pixel centre; normal = normalised mean of the exact face normals "
                     "of the pixel's triangles (the mesh is the height field)"}
    extra = {f"images_{k}": np.asarray(v).astype(np.float16) for k, v in (components or {}).items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, images=np.asarray(images).astype(np.float16), lights=np.asarray(lights, np.float32),
                        height_mm=truth["height_mm"], normals=truth["normals"].astype(np.float16), mask=mask,
                        wrinkles=truth["wrinkle_labels"] > 0, wrinkle_labels=truth["wrinkle_labels"],
                        pixel_size_mm=np.float32(hf.pixel_size_mm), meta=np.array(json.dumps(meta)), **extra)
    tmp.replace(path)
    print(f"{path.name}: {meta.get('render_seconds', '?')} s, {path.stat().st_size / 1e6:.2f} MB", flush=True)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help="scene names (see --list)")
    ap.add_argument("--all", action="store_true", help="every scene of the full set")
    ap.add_argument("--fast", action="store_true", help="the first small set")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--missing", action="store_true", help="only scenes without an npz yet")
    ap.add_argument("--variant", default=None)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    fast, full = _specs()
    by_name = {scene_name(s): s for s in full}
    if a.list:
        print("\n".join(by_name))
        return 0
    todo = full if a.all else fast if a.fast else [by_name[n] for n in a.names]
    if a.missing:
        todo = [s for s in todo if not (a.out / f"{scene_name(s)}.npz").exists()]
    variant = set_variant(a.variant)
    for s in todo:
        render_scene(s, variant, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
