"""Motion and spectral-multiplexing scenes of the physics bench (issue 19), rendered by Mitsuba 3: independent
evidence for ``reconstruct --align`` and the multiplexed capture.

Usage (from the checkout; needs the ``physics`` extra)::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so nice -n 10 python benchmarks/physics/motion.py
    # → tests/data/physics/motion/<family>-<seed>.npz (5–7 min per scene, 48 renders, on 2 shared cores)

Scene: :mod:`geometry`'s held-out ``cross`` seed 3 patch (the bench's train split is seed 1) plus the skin's
microrelief (:func:`skin_patch`; without it the aligner finds no texture to lock on), 192² px of 10.24 / 192 mm,
the mesh IS the height field (exact truth: :meth:`geometry.HeightField.truth`), Lambertian
skin albedo .6/.4/.3 (R/G/B) modulated by an **albedo texture on the mesh** (pigment mottling and pores, per
vertex, :func:`albedo_texture`), interreflection on (``path``, ``max_depth`` 12), orthographic camera
(:func:`scenes.sensor_dict`), 4 ``directional`` emitters at slant 40°, azimuths 45 + 90k° (:func:`scenes.light_dirs`).

Motion — the independent part: per exposure the MESH is moved rigidly by a Mitsuba transform (rotation about the
view axis, then a translation in the image plane: ``ScalarTransform4f.translate @ rotate``, applied to the
vertex positions as ``to_world`` would) and rendered again; the lights stay fixed (as in vivo), the albedo
texture moves with the mesh; no image is warped. Poses ``(dx_px, dy_px, rotation_deg)`` relative to frame 0
(x right, y up, counter-clockwise; the convention of ``synthetic.motion``): the truth is the rest pose.

Capture layouts (``hardware.capture_records.CapturePlan``'s defaults, frame times from ``hardware.timing``):

- sequential: 12 exposures, LED k × red, green, blue one at a time (colour fastest), each at its own
  mid-exposure time; stored (4, H, W, 3): channel c of image k is the exposure of LED k in colour c;
- multiplexed: 4 RGB frames, frame f lights LED f red, LED f+1 green, LED f+2 blue (indices mod 4) at once; a
  frame is rendered as the sum of its three dies' renders, each an emitter of irradiance π in its colour alone
  (light transport is linear; one render with three emitters picks one per sample and would need ~100× the
  samples for the same noise); stored as the camera's raw (4, H, W, 3) frames.

Sets: ``images`` static sequential; ``images_seq_model`` / ``images_mux_model`` under the SAME motion
(:data:`MOTION`, ``synthetic.motion.motion_track``) sampled at each layout's frame times; ``images_seq_worst`` /
``images_mux_worst`` under :data:`worst_case` poses (every frame 6 px and ±1° from frame 0);
``images_mux_static``. The static sets share their die renders (they differ by the camera only).

Camera model (:func:`camera`, applied after rendering, seeded; :data:`CAMERA`): exposure balance makes a white
Lambertian facing an LED read ``counts_per_radiance`` in every channel (sequential: each colour its own
exposure; multiplexed: one exposure, the dies' drives scaled by the exposure ratios — the same signal); the
multiplexed frame's channel c sees every lit die through its filter, ``o_c = Σ_j X[c, j] s_j`` (:data:`CROSSTALK`,
a stated Bayer-like matrix under 625/525/465 nm dies, not the simulated camera's); photon shot noise (Poisson in
electrons), Gaussian read noise, 8-bit quantisation (the thesis camera), clipping at full scale. Stored as uint8
counts in an npz whose members are LZMA-compressed (``np.load`` reads it; smaller than deflate on noisy counts).

Written in the bench format (:mod:`render`: truth keys, ``mask``, ``meta``; loadable by
``napari_skinps.validation.bench.load_bench_scene``) in ``tests/data/physics/motion/`` (not listed by
``bench_scenes``); ``poses_*`` (n, 3) hold the rendered poses, ``meta`` the camera, the crosstalk, the capture
records and every seed. Scored by ``tests/test_motion_bench.py``; docs/motion-evidence.md.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parent))
from geometry import HeightField, make_heightfield  # noqa: E402
from render import BORDER_MM, OUT, _render, set_variant  # noqa: E402
from scenes import MATERIALS, _mesh, integrator_dict, light_dirs, sensor_dict  # noqa: E402

MOTION_OUT = OUT / "motion"
SCENES = (("cross", 3),)  # held out: the bench's train split is seed 1
VIEW_PX, FIELD_MM, MARGIN_PX, SUBDIV = 192, 10.24, 24, 2
N_LIGHTS, SLANT_DEG, SPP = 4, 40.0, 128
MATERIAL = "lambert_skin"  # scenes.MATERIALS: diffuse .6/.4/.3 with interreflection (max_depth 12)
#: Drift, tremor, breathing and sway of a forehead held against the rig (``synthetic.motion.MotionModel``'s
#: fields): up to 5.9 px and 0.99° between the 12 sequential exposures (0.49 s), 1.3 px and 0.37° between the
#: 4 multiplexed frames (0.15 s).
MOTION = {"drift_px_per_s": 10.2, "tremor_px": 0.3, "breathing_px": 1.5, "breathing_hz": 0.25,
          "rotation_deg": 0.78, "rotation_hz": 0.5, "seed": 1}
#: Camera channel (rows) × LED colour (columns) response, diagonal 1: a Bayer sensor under narrow-band dies at
#: 625 / 525 / 465 nm (green filter sees most of the blue die, blue a fifth of the green; red nearly clean).
CROSSTALK = ((1.00, 0.08, 0.02), (0.12, 1.00, 0.35), (0.03, 0.22, 1.00))
#: The thesis camera's 8 bits (AVT Pike F100C, §4.3) with the project renderer's sensor noise
#: (``synthetic.rendering.NoiseParams``: full well 20 ke⁻ over the ADC range, read noise 10 e⁻ rms), so that
#: the difference to the project's own renders is the renderer; exposure set so a white Lambertian facing the
#: LED reads 190 counts (skin: 40–150, no clipping in a multiplexed frame).
CAMERA = {"bits": 8, "full_well_e": 20000.0, "read_noise_e": 10.0, "counts_per_radiance": 190.0}
#: Albedo texture (multiplicative, per channel R/G/B): pigment mottling (band-limited Gaussian noise, 0.25 mm
#: correlation), RMS per channel; pores: Gaussian dark spots (σ 30 µm, 0.8 per mm²), depth per channel
#: (melanin and shadowed pore walls darken blue most).
TEXTURE = {"mottle_rms": (0.04, 0.06, 0.08), "mottle_corr_mm": 0.25, "pores_per_mm2": 0.8,
           "pore_sigma_mm": 0.03, "pore_depth": (0.25, 0.3, 0.35)}


def skin_patch(family: str, seed: int) -> HeightField:
    """:mod:`geometry`'s patch plus the skin's microrelief: the project's polygonal line network
    (``synthetic.skin_surface.skin_height_field`` without wrinkles or form: primary lines ≈ 1 mm apart,
    35–60 µm deep, secondary ≈ 0.45 mm, 20–30 µm) evaluated on the mesh's vertex grid. The bench's own
    texture (4 µm RMS) is smoother than skin; the grooves stay the labelled wrinkles."""
    from napari_skinps.synthetic.skin_surface import skin_height_field

    hf = make_heightfield(family, seed, pixel_size_mm=FIELD_MM / VIEW_PX, view_px=VIEW_PX, margin_px=MARGIN_PX,
                          subdiv=SUBDIV)
    micro = skin_height_field(hf.z_mm.shape, pixel_size_mm=hf.step_mm, seed=seed, n_wrinkles=0,
                              form_undulation_mm=0.0).height_mm.astype(np.float64)
    return HeightField(hf.z_mm + micro - micro.mean(), hf.pixel_size_mm, hf.view_px, hf.margin_px, hf.subdiv,
                       hf.labels, family, seed, hf.grooves, hf.texture_rms_mm,
                       extra={"microrelief": "synthetic.skin_surface.skin_height_field(n_wrinkles=0, "
                                             f"form_undulation_mm=0, seed={seed}) on the vertex grid",
                              "microrelief_rms_mm": round(float(micro.std()), 5)})


def worst_case(n: int) -> np.ndarray:
    """(n, 3) poses: frame 0 at rest, every other frame 6 px away (golden-angle directions) and rotated ±1°."""
    a = np.deg2rad(137.5 * np.arange(n))
    rows = np.column_stack([6 * np.cos(a), 6 * np.sin(a), np.where(np.arange(n) % 2, 1.0, -1.0)])
    rows[0] = 0
    return rows


def frame_times(multiplexed: bool) -> np.ndarray:
    """Mid-exposure time (s) of every frame of the default plan (``hardware.timing``'s rig model)."""
    from napari_skinps.hardware.capture_records import CapturePlan
    from napari_skinps.hardware.timing import modelled_frames

    return np.array([s + e / 2 for s, e, _ in modelled_frames(CapturePlan(multiplexed=multiplexed))])


def model_poses(multiplexed: bool) -> np.ndarray:
    """The :data:`MOTION` trajectory at the layout's frame times, relative to frame 0."""
    from napari_skinps.synthetic.motion import MotionModel, motion_track, relative_motion

    return relative_motion(motion_track(frame_times(multiplexed), MotionModel(**MOTION)), 0)


def albedo_texture(hf, seed: int) -> np.ndarray:
    """(Hv·Wv, 3) float32 per-vertex albedo: :data:`scenes.ALBEDOS` skin × (1 + mottling) × (1 − pores)."""
    rng = np.random.default_rng([19, seed])
    n, step = hf.z_mm.shape[0], hf.step_mm
    t = ndimage.gaussian_filter(rng.standard_normal((n, n)), TEXTURE["mottle_corr_mm"] / step, mode="wrap")
    t = (t - t.mean()) / t.std()
    x, y = hf.vertex_xy()
    side = (n - 1) * step
    centres = rng.uniform(x.min(), x.max(), (rng.poisson(TEXTURE["pores_per_mm2"] * side ** 2), 2))
    pores = np.zeros((n, n))
    for cx, cy in centres:  # once per pore, not per pixel
        pores = np.maximum(pores, np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * TEXTURE["pore_sigma_mm"] ** 2)))
    base = np.array(MATERIALS[MATERIAL][1]["albedo"])
    alb = base * (1 + t[..., None] * np.array(TEXTURE["mottle_rms"])) * (1 - pores[..., None] *
                                                                        np.array(TEXTURE["pore_depth"]))
    return np.clip(alb, 0.02, 0.95).reshape(-1, 3).astype(np.float32)


def moved_vertices(hf, pose) -> np.ndarray:
    """The mesh's vertices moved by the Mitsuba transform of ``pose`` (rotation about z, then the shift)."""
    import mitsuba as mi

    dx, dy, rot = (float(v) for v in pose)
    T = (mi.ScalarTransform4f().translate([dx * hf.pixel_size_mm, dy * hf.pixel_size_mm, 0.0])
         @ mi.ScalarTransform4f().rotate([0.0, 0.0, 1.0], rot))
    M = np.array(T.matrix, dtype=np.float64)
    return hf.vertices() @ M[:3, :3].T + M[:3, 3]


def render_dies(hf, albedo, pose, dies, *, seed: int) -> np.ndarray:
    """(H, W, 3) radiance of the mesh in ``pose`` lit by ``dies`` [(light vector, colour index)], one render per
    die (emitter of irradiance π in its colour alone), summed."""
    import mitsuba as mi

    bsdf = mi.load_dict({"type": "diffuse", "reflectance": {"type": "mesh_attribute", "name": "vertex_albedo"}})
    mesh = _mesh("heightfield", moved_vertices(hf, pose), hf.faces(), bsdf)
    mesh.add_attribute("vertex_albedo", 3, mi.Float(albedo.ravel()))
    out = np.zeros((hf.view_px, hf.view_px, 3), np.float32)
    for i, (light, c) in enumerate(dies):
        irradiance = [0.0, 0.0, 0.0]
        irradiance[c] = float(np.pi)
        scene = {"type": "scene", "integrator": integrator_dict(MATERIAL), "sensor": sensor_dict(hf, spp=SPP),
                 "surface": mesh, "light": {"type": "directional", "direction": (-np.asarray(light)).tolist(),
                                            "irradiance": {"type": "rgb", "value": irradiance}}}
        out += _render(scene, SPP, seed + i)
    return out


def camera(signal, rng, *, mix: bool) -> np.ndarray:
    """Raw counts (uint8 at 8 bits) of linear radiance ``signal`` (..., 3): per-die colour j in channel j; ``mix``: the
    channels of one multiplexed exposure see every die through the :data:`CROSSTALK` filters."""
    s = np.asarray(signal, np.float64) * CAMERA["counts_per_radiance"]
    if mix:
        s = s @ np.asarray(CROSSTALK).T
    top = 2 ** CAMERA["bits"] - 1
    gain = CAMERA["full_well_e"] / top  # e⁻ per count
    e = rng.poisson(np.maximum(s, 0) * gain) + rng.normal(0.0, CAMERA["read_noise_e"], s.shape)
    return np.clip(np.round(e / gain), 0, top).astype(np.uint8 if CAMERA["bits"] <= 8 else np.uint16)


def sequential_set(hf, albedo, lights, poses, seed: int) -> np.ndarray:
    """(4, H, W, 3) radiance: channel c of image k = exposure 3k + c (LED k in colour c) in its pose."""
    out = np.zeros((len(lights), hf.view_px, hf.view_px, 3), np.float32)
    for k in range(len(lights)):
        for c in range(3):
            out[k, ..., c] = render_dies(hf, albedo, poses[3 * k + c], [(lights[k], c)], seed=seed + 10 * k + c)[..., c]
    return out


def multiplexed_set(hf, albedo, lights, poses, seed: int) -> np.ndarray:
    """(4, H, W, 3) per-die radiance of the multiplexed frames: frame f = LED f red, f+1 green, f+2 blue."""
    n = len(lights)
    return np.stack([render_dies(hf, albedo, poses[f], [(lights[(f + j) % n], j) for j in range(3)],
                                 seed=seed + 10 * f) for f in range(n)])


def capture_records() -> dict:
    """What the acquisitions record: the sequential capture order and the multiplexed frames' dies."""
    from napari_skinps.hardware.capture_records import CapturePlan

    seq, mux = CapturePlan(), CapturePlan(multiplexed=True)
    return {"sequential_taken": [[light, colour] for _, light, colour in seq.steps],
            "multiplex_frames": [[[i, c, p / 1000] for (i, c), p in d.items()] for d in mux.multiplex_frames],
            "exposures_us": dict(seq.exposures_us), "frame_exposure_us": mux.frame_exposure_us,
            "drive_permille": mux.drive_permille}


def _save_lzma(path: Path, arrays: dict) -> None:
    """An npz (``np.load`` reads it) whose members are LZMA-compressed, written atomically."""
    tmp = path.with_suffix(".tmp.npz")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_LZMA) as z:
        for name, a in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
            z.writestr(f"{name}.npy", buf.getvalue())
    tmp.replace(path)


def render_scene(family: str, seed: int, variant: str, out: Path = MOTION_OUT) -> Path:
    import mitsuba as mi

    hf = skin_patch(family, seed)
    lights = light_dirs(N_LIGHTS, SLANT_DEG)
    albedo = albedo_texture(hf, seed)
    poses = {"seq_model": model_poses(False), "seq_worst": worst_case(3 * N_LIGHTS),
             "mux_model": model_poses(True), "mux_worst": worst_case(N_LIGHTS)}
    t0 = time.perf_counter()
    base = 100_000 * seed
    radiance = {"static": sequential_set(hf, albedo, lights, np.zeros((12, 3)), base)}
    for i, name in enumerate(("seq_model", "seq_worst")):
        radiance[name] = sequential_set(hf, albedo, lights, poses[name], base + 1000 * (i + 1))
    for i, name in enumerate(("mux_model", "mux_worst")):
        radiance[name] = multiplexed_set(hf, albedo, lights, poses[name], base + 1000 * (i + 3))
    seconds = time.perf_counter() - t0
    # the static multiplexed frames from the static die renders: frame f channel j = LED f+j in colour j
    st = radiance["static"]
    radiance["mux_static"] = np.stack([np.stack([st[(f + j) % N_LIGHTS, ..., j] for j in range(3)], -1)
                                       for f in range(N_LIGHTS)])
    counts = {}
    for i, name in enumerate(("static", "seq_model", "seq_worst", "mux_static", "mux_model", "mux_worst")):
        counts[name] = camera(radiance[name], np.random.default_rng([19, seed, i]), mix=name.startswith("mux"))
    truth = hf.truth()
    border = round(BORDER_MM / hf.pixel_size_mm)
    mask = np.zeros((VIEW_PX, VIEW_PX), bool)
    mask[border:-border, border:-border] = True
    meta = {**hf.describe(), "material": MATERIAL, "albedo": list(MATERIALS[MATERIAL][1]["albedo"]),
            "albedo_texture": TEXTURE, "max_depth": MATERIALS[MATERIAL][1]["max_depth"], "split": "test",
            "n_lights": N_LIGHTS, "light_slant_deg": SLANT_DEG, "spp": SPP, "seed": seed,
            "render_seeds": "die render: 100000 seed + 1000 set + 10 frame (or LED) + colour; sets static 0, "
                            "seq_model 1, seq_worst 2, mux_model 3, mux_worst 4",
            "motion_model": MOTION, "frame_times_s": {"sequential": frame_times(False).round(6).tolist(),
                                                      "multiplexed": frame_times(True).round(6).tolist()},
            "camera": CAMERA, "crosstalk": [list(r) for r in CROSSTALK], "camera_noise_seeds": "[19, seed, set]",
            **capture_records(), "mitsuba_version": mi.__version__, "variant": variant,
            "render_seconds": round(seconds, 1), "border_px": border,
            "truth": "rest pose (frame 0): height = mesh vertex at the pixel centre; normal = normalised mean of "
                     "the exact face normals of the pixel's triangles (the mesh is the height field)",
            "units": "raw camera counts (uint8); radiance 1 = counts_per_radiance"}
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{family}-{seed}.npz"
    arrays = {"images": counts["static"], **{f"images_{k}": v for k, v in counts.items() if k != "static"},
              **{f"poses_{k}": v.astype(np.float32) for k, v in poses.items()},
              "lights": lights.astype(np.float32), "height_mm": truth["height_mm"],
              "normals": truth["normals"].astype(np.float16), "mask": mask, "wrinkles": truth["wrinkle_labels"] > 0,
              "wrinkle_labels": truth["wrinkle_labels"], "pixel_size_mm": np.float32(hf.pixel_size_mm),
              "meta": np.array(json.dumps(meta))}
    _save_lzma(path, arrays)
    print(f"{path.name}: {seconds:.0f} s, {path.stat().st_size / 1e6:.2f} MB", flush=True)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variant", default=None)
    a = ap.parse_args(argv)
    variant = set_variant(a.variant)
    for family, seed in SCENES:
        render_scene(family, seed, variant)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
