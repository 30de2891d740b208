"""A synthetic before/after study with known truth (Qt-free): subjects × visits × zones rendered by :mod:`.rendering`.

Per subject and zone one skin patch (:func:`~napari_skinps.synthetic.skin_surface.skin_height_field`, its own
seed) is the *surface*. Every visit re-images it: the camera's field is rotated about the field's centre and
shifted (the baseline visit too may be placed anywhere; here it is the reference placement), and the relief of
a follow-up visit of a treated subject is exactly ``(1 + change)`` times the baseline's (placebo: unchanged).
The surface is moved, then rendered (4 lights, red / green / blue, every effect of the renderer, its own noise
per visit), so each follow-up is an independent acquisition of a changed, repositioned skin, as at a real visit.

Capture. By default each visit is the rig's polarised capture (parallel + crossed analyser,
:func:`~napari_skinps.synthetic.rendering_polarised.render_polarised`); the reconstruction's default path uses the
crossed images, free of the specular reflection. Unpolarised (``polarised=False``), the specular term biases
Lambertian PS non-linearly in the slope: measured on 128 px patches of this study, a relief exactly 20 % shallower
then reconstructs only 17 % shallower in Sa (every channel), against 18.8-19.2 % from the crossed images.

Moving the surface. The patch is generated once on a canvas larger than the field (by the largest shift and
rotation sweep) at :data:`OVERSAMPLE` × the pixel density; that sampled surface, read through its cubic spline
(``scipy.ndimage.map_coordinates``), is the continuous surface every visit samples at its own pixel centres.
So the follow-up height equals ``(1 + change) · H(T(x))`` for the same ``H`` exactly; only the sampling at the
visit's pixel grid differs, as it would on skin.

Files written into ``out_dir`` (new or empty; atomic and exclusive via :func:`napari_skinps.io.output.output_folder`):

``manifest.csv``        ``subject_id, visit, zone, acquisition, group`` (acquisition relative to the manifest)
``captures/<subject>/<zone>/<visit>.skinps.tif``   each visit (ground truth height and normals included)
``ground_truth.json``   per acquisition: group, relief scale, rotation_deg, shift_px, shift_mm, the frame
                        convention below; the study's settings

Frame of the ground truth (x right, y up, mm; the project's camera frame, as
:mod:`napari_skinps.validation.registration`): a visit's pixel at planar position ``x`` (``x = col·px``,
``y = −row·px``) shows the skin point ``R(rotation_deg)·(x − c) + c + shift_mm`` of the baseline's frame, ``c``
the field's centre. A registration of that visit onto the baseline (baseline points → visit frame) is the
inverse: rotation ``−rotation_deg``.

Public objects
--------------
make_synthetic_study   write the study; returns the manifest's path.
OVERSAMPLE             canvas samples per pixel of the moved surface.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from .errors import SyntheticError

__all__ = ["OVERSAMPLE", "make_synthetic_study"]

#: Canvas samples per output pixel along each axis (the spline of the moved surface is ~exact at 2×).
OVERSAMPLE = 2
#: The study's default surface: two wrinkles deep enough for the default segmentation at any seed.
_SURFACE = {"n_wrinkles": 2, "wrinkle_depth_mm": (0.1, 0.25)}
#: Groups, in turn over the subjects: (name, takes the change?).
GROUPS = (("treated", True), ("placebo", False))


def _check(n_subjects, n_visits, change, max_shift_px, max_rotation_deg, size, pixel_size_mm):
    if isinstance(n_subjects, bool) or int(n_subjects) != n_subjects or n_subjects < 1:
        raise SyntheticError(f"n_subjects must be a positive integer, got {n_subjects!r}")
    if isinstance(n_visits, bool) or int(n_visits) != n_visits or n_visits < 2:
        raise SyntheticError(f"n_visits must be an integer ≥ 2 (a baseline and a follow-up), got {n_visits!r}")
    if not -1 < change < 10:
        raise SyntheticError(f"change must be a relative change > -1 (e.g. -0.2 for 20 % shallower), got {change!r}")
    if not (0 <= max_shift_px and 0 <= max_rotation_deg <= 45):
        raise SyntheticError(f"max_shift_px must be ≥ 0 and max_rotation_deg in [0, 45], got {max_shift_px!r}, "
                             f"{max_rotation_deg!r}")
    if int(size) != size or size < 32:
        raise SyntheticError(f"size must be an integer ≥ 32 px, got {size!r}")
    if not pixel_size_mm > 0:
        raise SyntheticError(f"pixel_size_mm must be > 0, got {pixel_size_mm!r}")


def _sample(canvas_spline, size: int, margin: int, rotation_deg: float, shift_px) -> np.ndarray:
    """The canvas surface seen by a field of ``size`` px rotated by ``rotation_deg`` (counter-clockwise, y up)
    about its centre and shifted by ``shift_px`` = (dx right, dy up), in the baseline field's pixels."""
    from scipy import ndimage

    t = np.deg2rad(rotation_deg)
    r, c = np.mgrid[:size, :size].astype(np.float64)
    centre = (size - 1) / 2.0
    x, y = c - centre, -(r - centre)                            # planar px, y up
    xs = np.cos(t) * x - np.sin(t) * y + shift_px[0]
    ys = np.sin(t) * x + np.cos(t) * y + shift_px[1]
    rows = (-ys + centre + margin) * OVERSAMPLE + (OVERSAMPLE - 1) / 2.0  # pixel centre → canvas sample index
    cols = (xs + centre + margin) * OVERSAMPLE + (OVERSAMPLE - 1) / 2.0
    return ndimage.map_coordinates(canvas_spline, [rows, cols], order=3, prefilter=False).astype(np.float32)


def make_synthetic_study(out_dir, *, n_subjects: int = 3, n_visits: int = 2, change: float = -0.2,
                         max_shift_px: float = 4, max_rotation_deg: float = 2, size: int = 128, seed: int = 0,
                         pixel_size_mm: float = 0.1, zones=("forehead",), surface=None, polarised: bool = True,
                         subjects=None, overwrite: bool = False) -> Path:
    """Render a before/after study with known repositioning and relief change (module docstring).

    Parameters
    ----------
    out_dir : path-like
        New or empty folder (the manifest, the acquisitions, the ground truth go in it).
    n_subjects : int
        Subjects ``S001``, ``S002``, …; groups :data:`GROUPS` in turn (treated, placebo, treated, …).
    n_visits : int
        Visits ``V0`` (baseline), ``V1``, … per subject and zone.
    change : float
        Relative relief change of every follow-up of a treated subject (``-0.2``: 20 % shallower); placebo 0.
    max_shift_px, max_rotation_deg : float
        Each follow-up's field is shifted by a random vector of length ≤ ``max_shift_px`` and rotated by a
        random angle in ±``max_rotation_deg`` relative to the baseline's.
    size : int
        Field side, pixels.
    seed : int
        Seed of the surfaces (one per subject and zone), placements and noise.
    pixel_size_mm : float
        Pixel side on the skin, mm (recorded in every acquisition).
    zones : sequence of str
        Zone names (one surface each).
    surface : SkinSurfaceParams, optional
        Surface parameters; default two wrinkles 0.1–0.25 mm deep on the standard microrelief.
    polarised : bool
        Render the parallel + crossed polarised capture (default) or the unpolarised one (module docstring).
    subjects : collection of str, optional
        Write only these subjects (e.g. ``{"S039"}``) of the ``n_subjects``-subject study, exactly as the whole
        study renders them (same surfaces, placements and noise): one subject of a large study, cheaply.
    overwrite : bool
        Replace a previous synthetic study in ``out_dir``.

    Returns
    -------
    Path
        ``out_dir/manifest.csv``.
    """
    import dataclasses

    from scipy import ndimage

    from ..acquisition import AcquisitionMetadata
    from ..io.jsonio import json_text
    from ..io.native import write_acquisition
    from ..io.output import output_folder
    from .rendering import light_ring, render_height_field
    from .rendering_polarised import render_polarised
    from .skin_surface import SkinSurfaceParams, skin_height_field

    _check(n_subjects, n_visits, change, max_shift_px, max_rotation_deg, size, pixel_size_mm)
    names = [f"S{i + 1:03d}" for i in range(int(n_subjects))]
    keep = set(names) if subjects is None else {subjects} if isinstance(subjects, str) else set(subjects)
    if not keep or not keep <= set(names):
        raise SyntheticError(f"subjects must name some of {names[0]}..{names[-1]}, got "
                             f"{sorted(keep - set(names)) or 'none'}")
    size, ps = int(size), float(pixel_size_mm)
    params = surface if surface is not None else dataclasses.replace(SkinSurfaceParams(), **_SURFACE)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x57D1]))
    # the canvas must hold every field: centre ± (half diagonal + shift) + a spline margin
    half = (size - 1) / 2.0
    reach = half * np.sqrt(2) * max(np.cos(np.pi / 4 - np.deg2rad(max_rotation_deg)), 1 / np.sqrt(2)) + max_shift_px
    margin = int(np.ceil(reach - half)) + 4
    side = size + 2 * margin
    lights = light_ring(4, 40.0)
    rows, truth = [], {}

    def not_ours(folder):
        return None if (folder / "ground_truth.json").is_file() else "not a synthetic study"

    with output_folder(out_dir, overwrite=overwrite, not_ours=not_ours, what="synthetic study") as tmp:
        for i in range(int(n_subjects)):
            subject = names[i]
            group, treated = GROUPS[i % len(GROUPS)]
            for z, zone in enumerate(zones):
                surf_seed = int(seed) * 1000 + 10 * i + z
                if subject in keep:
                    canvas = skin_height_field((side * OVERSAMPLE, side * OVERSAMPLE), pixel_size_mm=ps / OVERSAMPLE,
                                               seed=surf_seed, params=params).height_mm
                    spline = ndimage.spline_filter(canvas.astype(np.float64), order=3)
                for v in range(int(n_visits)):
                    visit = f"V{v}"
                    if v == 0:
                        rot, shift, scale = 0.0, (0.0, 0.0), 1.0
                    else:
                        ang = rng.uniform(0, 2 * np.pi)
                        length = max_shift_px * np.sqrt(rng.uniform())    # uniform over the disc
                        shift = (float(length * np.cos(ang)), float(length * np.sin(ang)))
                        rot = float(rng.uniform(-max_rotation_deg, max_rotation_deg))
                        scale = 1.0 + change if treated else 1.0
                    if subject not in keep:  # its placement drawn all the same: the others' stay the whole study's
                        continue
                    height = np.float32(scale) * _sample(spline, size, margin, rot, shift)
                    md = AcquisitionMetadata(subject_id=subject, body_site=f"{zone} (synthetic)",
                                             notes=f"synthetic study visit {visit}",
                                             extra={"study": {"visit": visit, "zone": zone, "group": group}})
                    kw = dict(pixel_size_mm=ps, light_dirs=lights, channels=("red", "green", "blue"),
                              seed=int(seed) * 100003 + 1000 * i + 10 * v + z, metadata=md)
                    acq = (render_polarised(height, **kw).acquisition if polarised
                           else render_height_field(height, **kw))
                    rel = Path("captures") / subject / zone / f"{visit}.skinps.tif"
                    (tmp / rel.parent).mkdir(parents=True, exist_ok=True)
                    write_acquisition(acq, tmp / rel)
                    rows.append({"subject_id": subject, "visit": visit, "zone": zone,
                                 "acquisition": rel.as_posix(), "group": group})
                    truth[rel.as_posix()] = {
                        "subject_id": subject, "visit": visit, "zone": zone, "group": group,
                        "relief_scale": scale, "rotation_deg": rot, "shift_px": list(shift),
                        "shift_mm": [s * ps for s in shift], "surface_seed": surf_seed}
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=["subject_id", "visit", "zone", "acquisition", "group"],
                                lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        (tmp / "manifest.csv").write_text(buf.getvalue(), encoding="utf-8")
        record = {"format": "napari-skinps/synthetic-study/1",
                  "frame": ("a visit's pixel at planar x (x = col*px, y = -row*px, mm) shows the baseline frame's "
                            "point R(rotation_deg)(x - c) + c + shift_mm, c the field centre"),
                  "settings": {"n_subjects": int(n_subjects), "n_visits": int(n_visits), "change": float(change),
                               "max_shift_px": float(max_shift_px), "max_rotation_deg": float(max_rotation_deg),
                               "size": size, "seed": int(seed), "pixel_size_mm": ps, "zones": list(zones),
                               "polarised": bool(polarised),
                               "groups": {g: (change if t else 0.0) for g, t in GROUPS}},
                  "acquisitions": truth}
        (tmp / "ground_truth.json").write_text(json_text(record), encoding="utf-8")
    return Path(out_dir).resolve() / "manifest.csv"
