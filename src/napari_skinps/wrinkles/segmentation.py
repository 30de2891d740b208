"""Automatic wrinkle segmentation of a height map (thesis §4.6.3), parameters in mm.

Public objects
--------------
SegmentationParams     frozen record of the detection parameters (cut-offs, thresholds, sizes; all mm).
RIDGE_THRESHOLDS       default ridge-response threshold (fraction of the maximum) per ridge filter.
SEGMENTATION_METHODS   registry ``method -> core detector``: "watershed" (thesis), "sato", "frangi", "meijering".
segment_wrinkles       dispatcher: height map -> (H, W) int32 wrinkle labels (0 = background).
valley_depth           re-exported from :mod:`napari_skinps.wrinkles.valleys` (depth below the bridged reference, mm).
wrinkle_mask           boolean mask of a labels image (``labels > 0``), validated.
SegmentationError      raised for invalid inputs (a ``ValueError``; defined in :mod:`napari_skinps.wrinkles.valleys`).

Algorithm (common to all methods; see docs/segmentation.md for the equations)
------------------------------------------------------------------------------
1. Valley depth ``D`` below the bridged Gaussian reference surface (:func:`napari_skinps.wrinkles.valleys.valley_depth`:
   quadric form removed, ISO 16610-61 low-pass of cut-off ``cutoff_mm`` as a normalised convolution), i.e.
   ``-D`` is the thesis' high-pass of the height. It is evaluated twice: the second time the first-pass
   cores (and ``exclusion_mm`` around them) get zero weight, so the reference bridges the wrinkles instead of
   sagging into them.
2. Wrinkle cores (per method, the only step that differs): ``"watershed"`` -- connected pixels whose
   (λs-smoothed) depth reaches ``depth_threshold_mm`` (with hysteresis down to ``hysteresis_fraction`` of it); ``"sato"``/``"frangi"``/``"meijering"`` -- in addition
   at least ``line_fraction`` of a core's pixels must reach ``ridge_threshold`` x the maximum of the
   scikit-image Hessian valley filter (``black_ridges=True``, scales ``sigmas_mm``) on the high-passed height. Cores smaller than ``min_area_mm2`` or shorter than
   ``min_length_mm`` (skeleton length) are dropped; with ``seeds`` the cores are chosen by the seeds.
3. Marker-controlled watershed (skimage.segmentation.watershed, ref. [1]) of the elevation ``-D`` from the
   cores, restricted to pixels below the reference (``D > 0``) within ``max_width_mm / 2`` (Chebyshev) of a
   core's centre line; each basin is then cut to ``D >= extent_fraction * D_c`` where ``D_c`` is the largest
   centre-line depth within that distance (the FWHM region for ``extent_fraction = 0.5``).

References
----------
[1] Beucher S., Meyer F. (1993) The morphological approach to segmentation: the watershed transformation.
    Mathematical Morphology in Image Processing, pp. 433-481. (thesis ref. [105])
[2] Sato Y. et al. (1998) Three-dimensional multi-scale line filter for segmentation and visualization of
    curvilinear structures in medical images. Med. Image Anal. 2(2):143-168. doi:10.1016/S1361-8415(98)80009-1
[3] Frangi A. F. et al. (1998) Multiscale vessel enhancement filtering. MICCAI'98, LNCS 1496:130-137.
    doi:10.1007/BFb0056195
[4] Meijering E. et al. (2004) Design and validation of a tool for neurite tracing and analysis in
    fluorescence microscopy images. Cytometry A 58(2):167-176. doi:10.1002/cyto.a.20022
[5] Canny J. (1986) A computational approach to edge detection. IEEE TPAMI 8(6):679-698.
    doi:10.1109/TPAMI.1986.4767851 (hysteresis thresholding)
Thesis §4.6.3 (areal Gaussian high-pass of the PS height, eq. 4.2, then watershed), ISO 16610-61.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy import ndimage
from skimage import filters as skfilters
from skimage import segmentation

from .skeleton import label_skeleton, skeleton_length_px
# package-private helpers of the valley-depth module (shared, not part of the public API)
from .valleys import (SegmentationError, _is_pos, _is_real, _square_max, _valley_depth, check_height,
                      check_pixel_size, masked_lowpass, valley_depth)

__all__ = ["RIDGE_THRESHOLDS", "SEGMENTATION_METHODS", "SegmentationError", "SegmentationParams",
           "segment_wrinkles", "valley_depth", "wrinkle_mask"]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class SegmentationParams:
    """Wrinkle detection parameters; every length in mm (defaults suit ~65 mm skin patches at ~0.065 mm/px).

    Parameters
    ----------
    cutoff_mm : float
        Cut-off λc (mm) of the ISO 16610-61 Gaussian reference surface (the thesis' high-pass, eq. 4.2).
        Must be several times the widest wrinkle: the first (unbridged) pass keeps only ~50 % of the depth
        of a 0.8 mm wide wrinkle at λc = 2.5 mm but ~70 % at 5 mm; far below the skin form (radii of
        hundreds of mm, removed with a quadric first). Measured best of 2.5 / 5 / 8 mm on the renderer.
    smoothing_mm : float or None
        Short cut-off λs (mm) of a Gaussian low-pass applied to the depth before thresholding the cores, to
        suppress the shallow, narrow microrelief lines (0.1-0.2 mm wide); ``None`` disables it.
    depth_threshold_mm : float
        Minimum valley depth (mm) of a wrinkle core (after λs smoothing). Skin microrelief lines are
        ~0.02-0.06 mm deep, forehead wrinkles ~0.04-0.3 mm.
    hysteresis_fraction : float
        Hysteresis: a core also takes the connected pixels at least this fraction of ``depth_threshold_mm``
        deep (skimage.filters.apply_hysteresis_threshold), so a shallow wrinkle is not broken into pieces
        where its depth dips (0.75 measured best of 0.6 / 0.75 / 1 on the renderer).
    extent_fraction : float
        A wrinkle's extent is where its depth is at least this fraction of the depth on its centre line
        (0.5 = full width at half maximum, the definition used for the widths).
    max_width_mm : float
        Largest wrinkle width (mm): pixels farther than half of it from a centre line (in rows or columns:
        a square neighbourhood) are never wrinkle.
    exclusion_mm : float
        Margin (mm, square dilation) around the first-pass cores, given zero weight with them in the second
        reference-surface pass.
    min_length_mm : float
        Cores whose skeleton is shorter than this (mm) are dropped (microrelief pits and crossings).
    min_area_mm2 : float
        Cores smaller than this area (mm²) are dropped.
    sigmas_mm : tuple of float
        Scales (mm, Gaussian σ) of the ridge filters (``"sato"``, ``"frangi"``, ``"meijering"``); a wrinkle of
        FWHM ``w`` responds best at σ ≈ w / 2.355.
    ridge_threshold : float or None
        Ridge-filter core threshold as a fraction (0-1) of the strongest response in the valid region;
        ``None`` uses the method's default in :data:`RIDGE_THRESHOLDS` (Frangi's vesselness is much more
        peaked than Sato's or Meijering's response, so it needs a lower fraction).
    line_fraction : float
        Ridge methods: a core is kept only if at least this fraction of its pixels reach the ridge threshold.
    seed_radius_mm : float
        A seed snaps to the deepest pixel within this radius (mm) before its wrinkle is grown.
    seed_min_depth_mm : float
        A seed whose (snapped) depth is below this (mm) lies on flat skin and marks nothing.
    """

    cutoff_mm: float = 5.0
    smoothing_mm: float | None = 0.6
    depth_threshold_mm: float = 0.03
    hysteresis_fraction: float = 0.75
    extent_fraction: float = 0.5
    max_width_mm: float = 1.5
    exclusion_mm: float = 0.6
    min_length_mm: float = 2.0
    min_area_mm2: float = 0.5
    sigmas_mm: tuple[float, ...] = (0.12, 0.2, 0.3)
    ridge_threshold: float | None = None
    line_fraction: float = 0.5
    seed_radius_mm: float = 0.3
    seed_min_depth_mm: float = 0.005

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("smoothing_mm", "ridge_threshold") and v is None:
                continue
            if f.name == "sigmas_mm":
                if not (isinstance(v, tuple) and v and all(_is_pos(s) for s in v)):
                    raise SegmentationError(f"sigmas_mm must be a non-empty tuple of positive mm values, got {v!r}")
                continue
            if f.name in ("min_length_mm", "min_area_mm2", "exclusion_mm", "seed_radius_mm",
                          "seed_min_depth_mm"):
                ok = _is_real(v) and v >= 0
            elif f.name in ("extent_fraction", "ridge_threshold"):
                ok = _is_real(v) and 0 < v < 1
            elif f.name in ("hysteresis_fraction", "line_fraction"):
                ok = _is_real(v) and 0 < v <= 1
            else:
                ok = _is_pos(v)
            if not ok:
                raise SegmentationError(f"SegmentationParams.{f.name} has an invalid value {v!r} "
                                        f"(lengths are positive mm, fractions lie in (0, 1))")
        if self.smoothing_mm is not None and not self.smoothing_mm < self.cutoff_mm:
            raise SegmentationError(f"SegmentationParams.smoothing_mm ({self.smoothing_mm}) must be smaller "
                                    f"than cutoff_mm ({self.cutoff_mm})")


def wrinkle_mask(labels) -> np.ndarray:
    """Boolean wrinkle mask of a labels image.

    Parameters
    ----------
    labels : (H, W) integer array_like
        Wrinkle labels, 0 = background.

    Returns
    -------
    (H, W) bool ndarray
        ``labels > 0``.
    """
    lab = np.asarray(labels)
    if lab.ndim != 2 or not np.issubdtype(lab.dtype, np.integer):
        raise SegmentationError(f"labels must be a 2-D integer array, got shape {lab.shape} dtype {lab.dtype}")
    return lab > 0


# --- step 2: cores ------------------------------------------------------------------------------------------
def _lines_watershed(highpass_mm, valid, p, dx):
    """Thesis method: no shape test; the cores are the pixels whose smoothed depth reaches the threshold."""
    return valid


def _ridge(name):
    def lines(highpass_mm, valid, p, dx):
        # looked up when used: skimage.filters loads its ridge module (and scipy.stats, ~1-2 s) on first access
        fn = getattr(skfilters, name)
        # the ridge filters need finite input: invalid pixels get the reference level (high-pass 0)
        img = np.where(valid, highpass_mm, 0.0)
        resp = fn(img, sigmas=[s / dx for s in p.sigmas_mm], black_ridges=True, mode="reflect")
        resp = np.where(valid, resp, 0.0)
        top = resp.max()
        frac = RIDGE_THRESHOLDS[name] if p.ridge_threshold is None else p.ridge_threshold
        return valid & (resp >= frac * top) if top > 0 else np.zeros_like(valid)
    lines.__name__ = f"_lines_{name}"
    lines.__doc__ = f"Line-like pixels: skimage.filters.{name} (dark ridges) >= ridge_threshold x max."
    return lines


#: default ``ridge_threshold`` per ridge filter (fraction of the maximum response; tuned on the renderer).
RIDGE_THRESHOLDS = {"sato": 0.15, "frangi": 0.01, "meijering": 0.15}

#: method -> line detector ``f(highpass_mm, valid, params, pixel_size_mm) -> (H, W) bool``; the wrinkle cores
#: are its pixels whose smoothed valley depth reaches ``depth_threshold_mm``.
SEGMENTATION_METHODS = {
    "watershed": _lines_watershed,
    "sato": _ridge("sato"),
    "frangi": _ridge("frangi"),
    "meijering": _ridge("meijering"),
}


# --- seeds --------------------------------------------------------------------------------------------------
def _check_seeds(seeds, shape) -> np.ndarray:
    pts = np.asarray(seeds, dtype=np.float64)
    if pts.size == 0:
        return np.zeros((0, 2), dtype=np.intp)
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.isfinite(pts).all():
        raise SegmentationError(f"seeds must be an (N, 2) array of finite (row, col) pixel coordinates, got "
                                f"shape {pts.shape}; divide a napari Points layer's data by its scale")
    rc = np.rint(pts).astype(np.intp)
    bad = (rc < 0).any(axis=1) | (rc[:, 0] >= shape[0]) | (rc[:, 1] >= shape[1])
    if bad.any():
        raise SegmentationError(f"seeds {pts[bad].tolist()} lie outside the height map of shape {shape} "
                                f"((row, col) pixel coordinates expected)")
    return rc


def _seeded_cores(depth_s, cand_lab, valid, rc, p, dx):
    """One core per seed: the candidate core under the (snapped) seed, else the connected region with at
    least ``extent_fraction`` of the seed's depth. Seeds on the same core share its label."""
    r = max(0, int(round(p.seed_radius_mm / dx)))
    d = np.where(valid, depth_s, -np.inf)
    cores = np.zeros(depth_s.shape, dtype=np.int32)
    n = 0
    for r0, c0 in rc:  # light loop over the user's seeds (a few), each O(window) or one flood fill
        win = d[max(0, r0 - r): r0 + r + 1, max(0, c0 - r): c0 + r + 1]
        k = np.unravel_index(np.argmax(win), win.shape)
        rs, cs = max(0, r0 - r) + k[0], max(0, c0 - r) + k[1]
        if cores[rs, cs]:
            continue
        if cand_lab[rs, cs]:
            region = cand_lab == cand_lab[rs, cs]
        elif np.isfinite(d[rs, cs]) and d[rs, cs] >= p.seed_min_depth_mm:
            ds = d[rs, cs]
            region = segmentation.flood(np.minimum(d, ds), (rs, cs), tolerance=(1 - p.extent_fraction) * ds)
        else:
            continue  # a seed on flat skin, a ridge or an invalid pixel marks no wrinkle
        n += 1
        cores[region & (cores == 0)] = n
    return cores, n


# --- dispatcher ---------------------------------------------------------------------------------------------
def _cores(depth_s, lines, valid, p, dx, rc):
    # hysteresis (Canny 1986): a core is connected pixels >= hysteresis_fraction x threshold that reach the
    # threshold somewhere, so a shallow wrinkle whose depth dips along its length stays in one piece
    deep = skfilters.apply_hysteresis_threshold(np.where(valid, np.nan_to_num(depth_s, nan=-1.0), -1.0),
                                                p.hysteresis_fraction * p.depth_threshold_mm, p.depth_threshold_mm)
    cand, n = ndimage.label(deep, structure=_EIGHT)
    if rc is not None:
        return (*_seeded_cores(depth_s, cand, valid, rc, p, dx), None)
    if n == 0:
        return cand.astype(np.int32), 0, cand.astype(np.int32)
    count = np.bincount(cand.ravel(), minlength=n + 1)
    skel = label_skeleton(cand, touching=False)
    length = skeleton_length_px(skel, n) * dx
    keep = (count * dx * dx >= p.min_area_mm2) & (length >= p.min_length_mm)
    # ridge methods: a whole core is kept or dropped by its share of line-like pixels (a pixel-wise AND would
    # break a wrinkle wherever the filter response dips)
    line_share = np.bincount(cand[lines & deep], minlength=n + 1) / np.maximum(count, 1)
    keep &= line_share >= p.line_fraction
    keep[0] = False
    new = np.zeros(n + 1, dtype=np.int32)
    new[keep] = np.arange(1, int(keep.sum()) + 1)
    # the cores' centre lines too: thinning is local and the candidates are 8-separated, so the skeleton of
    # the kept ones is the candidates' skeleton on them
    return new[cand], int(keep.sum()), new[skel]


def _smooth(depth, valid, p, dx):
    """λs Gaussian low-pass of the depth over the valid pixels (suppresses the narrow microrelief lines)."""
    if p.smoothing_mm is None:
        return depth
    return masked_lowpass(np.nan_to_num(depth), valid, cutoff_mm=p.smoothing_mm, pixel_size_mm=dx,
                          min_weight=1e-3)


def segment_wrinkles(height_mm, *, pixel_size_mm: float, method: str = "watershed",
                     params: SegmentationParams | None = None, mask=None, seeds=None) -> np.ndarray:
    """Segment the wrinkles of a height map (thesis §4.6.3: areal Gaussian high-pass, then watershed).

    Parameters
    ----------
    height_mm : (H, W) array_like of float
        Height map in mm (z toward the camera, so wrinkles are valleys); NaN marks invalid pixels. Form
        need not be removed (the reference surface follows it).
    pixel_size_mm : float
        Pixel pitch in mm (the napari layer ``scale``).
    method : {"watershed", "sato", "frangi", "meijering"}
        How the wrinkle cores are found (module docstring): ``"watershed"`` -- the thesis method, valley depth
        threshold only; the others additionally require a line-like Hessian response (scikit-image ridge
        filters with ``black_ridges=True``), which rejects blob-like pits and network crossings at the cost
        of ~0.3-1 s per megapixel.
    params : SegmentationParams, optional
        Detection parameters (mm); ``None`` uses the defaults.
    mask : (H, W) bool array_like, optional
        Region of interest / valid pixels (True = use). Nothing is detected outside it, and it does not
        contribute to the reference surface.
    seeds : (N, 2) array_like of float, optional
        ``(row, col)`` pixel coordinates of the height map, i.e. for a Points layer ``pts`` over the height
        layer ``img``: ``(pts.data * pts.scale + pts.translate - img.translate) / img.scale`` (= ``pts.data``
        if both layers share scale and translate; = ``pts.data / img.scale`` for points drawn in mm on an
        unscaled Points layer over an untranslated image). Rounded to the nearest pixel. If given, only wrinkles marked by a seed are returned: each seed snaps to the deepest
        pixel within ``params.seed_radius_mm``; if that pixel lies on an automatic core, the core is kept
        (whatever its size), otherwise the seed grows its own core (connected pixels with at least
        ``extent_fraction`` of its depth). Seeds on the same wrinkle share one label; labels follow the order
        of the seeds (first seed = 1). A seed shallower than ``params.seed_min_depth_mm`` (flat skin, a
        ridge) or on an invalid pixel marks nothing; an empty array marks no wrinkle (pass ``None`` for the
        automatic detection).

    Returns
    -------
    (H, W) int32 ndarray
        Wrinkle labels: 0 = background, 1..N = wrinkles (consecutive), 0 outside ``mask`` and at NaN heights.

    Raises
    ------
    SegmentationError
        Unknown ``method`` (lists the valid ones), missing or non-positive ``pixel_size_mm``, non-2-D height,
        mask of another shape or not boolean, no valid pixel, malformed or out-of-range seeds.

    Notes
    -----
    Choose ``"watershed"`` for speed and for wrinkles that clearly stand out by depth; a ridge filter when
    microrelief crossings of similar depth produce false detections. ``"sato"`` is the most uniform along
    a wrinkle, ``"frangi"`` suppresses blobs most strongly, ``"meijering"`` responds to thin lines.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:200, 0:200] * 0.05
    >>> z = -0.1 * np.exp(-0.5 * ((yy - 5.0) / 0.2) ** 2)        # 0.1 mm deep groove along x at y = 5 mm
    >>> lab = segment_wrinkles(z, pixel_size_mm=0.05)
    >>> int(lab.max()), int((lab[:, 100] > 0).sum())  # one wrinkle; FWHM 0.47 mm = 9.4 px, λs smoothing: +1 px
    (1, 11)
    """
    if method not in SEGMENTATION_METHODS:
        raise SegmentationError(f"unknown segmentation method {method!r}; valid methods: "
                                f"{', '.join(map(repr, SEGMENTATION_METHODS))}")
    p = SegmentationParams() if params is None else params
    if not isinstance(p, SegmentationParams):
        raise SegmentationError(f"params must be a SegmentationParams or None, got {type(params).__name__}")
    dx = check_pixel_size(pixel_size_mm)
    z, valid = check_height(height_mm, mask)
    rc = None if seeds is None else _check_seeds(seeds, z.shape)

    # 1. first pass: plain high-pass; line detector on it (once); provisional cores -> excluded from pass 2
    d1 = _valley_depth(z, valid, dx, p.cutoff_mm)
    lines = SEGMENTATION_METHODS[method](np.where(valid, -d1, 0.0), valid, p, dx)
    depth_s = _smooth(d1, valid, p, dx)
    cores1, n1, _ = _cores(depth_s, lines, valid, p, dx, rc)
    if n1:
        depth = _valley_depth(z, valid, dx, p.cutoff_mm, cores1 > 0, p.exclusion_mm)
        # the two depths differ by the change of the reference surface, which varies on the scale of λc >> λs:
        # the λs low-pass passes it unchanged (transmission >= 0.99), so smoothing it again is not needed
        depth_s = depth_s + (depth - d1)
    # 2. cores on the refined depth
    cores, n, centre = _cores(depth_s, lines, valid, p, dx, rc)
    if n == 0:
        return np.zeros(z.shape, dtype=np.int32)
    # 3. watershed of -depth from the cores, within max_width/2 of a centre line, cut at extent_fraction
    if centre is None:  # seeded cores may touch: skeletonised apart
        centre = label_skeleton(cores, touching=True)
    missing = np.bincount(centre.ravel(), minlength=n + 1) == 0   # tiny cores with an empty skeleton
    missing[0] = False
    if missing.any():
        centre = np.where(missing[cores], cores, centre)
    r = max(1, int(round(0.5 * p.max_width_mm / dx)))
    # centre-line depth around each centre line: separable running maxima over ±r px (Chebyshev
    # neighbourhood; O(N) per axis, several times faster than a Euclidean distance transform with indices)
    dc = _square_max(np.where(centre > 0, depth_s, -np.inf), r)
    allowed = valid & (depth_s > 0) & np.isfinite(dc)
    ws = segmentation.watershed(np.where(valid, -depth_s, 0.0), markers=np.where(allowed, cores, 0),
                                mask=allowed | (cores > 0))
    out = np.where((depth_s >= p.extent_fraction * dc) & valid, ws, 0)
    return segmentation.relabel_sequential(out.astype(np.int32))[0].astype(np.int32)
