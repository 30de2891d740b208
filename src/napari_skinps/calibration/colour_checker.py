"""ColorChecker 24: reference values, chart geometry, detection and robust patch statistics.

Public objects
--------------
CHART_EDITION              the reference edition: ``"ColorChecker24 - After November 2014"`` (X-Rite, D50 data).
PATCH_NAMES                the 24 patch names, row by row (dark skin … black 2); the neutral row is 18–23.
NEUTRAL_PATCHES            indices of the neutral (last) row, white first.
reference_srgb_linear      (24, 3) reference values in linear sRGB, D65 (Bradford-adapted from the chart's D50).
patch_polygons             (24, 4, 2) patch outlines (row, col) from the chart's four corners: a Shapes overlay.
detect_chart               the chart's four corners by colour-checker-detection (segmentation method).
PatchStatistics            robust per-patch values, spread, saturated fraction.
patch_statistics           sample the 24 patches of an image given the four corners (perspective warp).
render_chart               synthetic image of the chart under a perspective (test support, demos).
ChartError                 raised when the chart is not found or its patches are unusable (a ``ValueError``).

The colour-correction matrix fitted on these patches, ΔE2000 and the whole chart step are in
:mod:`napari_skinps.calibration.colour_correction`.

Geometry
--------
Chart coordinates (u, v) count patch cells: u ∈ [0, 6] across the 6 columns, v ∈ [0, 4] down the 4 rows, with
"dark skin" in the cell at the top left and the neutral row at the bottom. The four **corners** are the image
positions (row, col), in pixels, of the patch grid's outer corners, in the order top-left (u, v) = (0, 0),
top-right (6, 0), bottom-right (6, 4), bottom-left (0, 4). The homography between the two is
``cv2.getPerspectiveTransform`` [1]_. A patch is sampled inside its cell, ``margin`` (a fraction of the cell) away
from every side, so the dark gaps between patches and a slightly misplaced corner do not reach the sample.

Detection
---------
colour-checker-detection's segmentation finds the square swatches and a rectangle around their cluster,
oriented against the reference colours. It keeps only clusters whose rectangle has an aspect ratio within
1.35–1.65; a chart seen under a moderate perspective falls outside (on 36 clean rendered charts with corners
moved by 6 % of the chart height, 9 were "not found"), so the range is widened to :data:`ASPECT_RANGE`. A
rectangle cannot follow a perspective either (corners 17 px off on a tilted 256 px chart, up to a cell at
1024 px), so :func:`detect_chart` starts from the quadrilateral around the segmented swatches (their convex
hull reduced to four corners) and refines it by a homography through the swatch centres: corners within
0.3–2.5 px on synthetic charts, rotated, upside-down or tilted. A chart whose swatches the segmentation does not
find (too small, or so oblique that they are no longer near-square: corners moved by ≳ 10 % of the chart
height) is reported as not found: place the four corners by hand.

References
----------
.. [1] R. Hartley and A. Zisserman, *Multiple View Geometry in Computer Vision*, 2nd ed., CUP (2004), §4.1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CalibrationError

__all__ = [
    "CHART_EDITION",
    "NEUTRAL_PATCHES",
    "PATCH_NAMES",
    "ChartError",
    "PatchStatistics",
    "detect_chart",
    "patch_polygons",
    "patch_statistics",
    "reference_srgb_linear",
    "render_chart",
]

#: The chart edition whose reference values are used (colour-science ``CCS_COLOURCHECKERS`` key).
CHART_EDITION = "ColorChecker24 - After November 2014"
ROWS, COLS = 4, 6
#: Indices of the neutral row (white 9.5 … black 2), spectrally nearly flat (thesis §4.5.2).
NEUTRAL_PATCHES = tuple(range(18, 24))
#: A patch with more than this fraction of its sampled pixels at the saturation level is "saturated".
MAX_SATURATED_FRACTION = 0.01
#: Aspect ratios of the swatch cluster's rectangle kept as a chart (colour-checker-detection: 1.35–1.65).
ASPECT_RANGE = (1.0, 2.5)
_STATISTICS = ("median", "trimmed_mean")


class ChartError(CalibrationError):
    """The chart was not found, or its patches cannot be used (saturated, wrong count, degenerate fit)."""


def _colour():
    import colour  # colour-science: imported on use (it takes ~1 s)

    return colour


def _chart_data():
    return _colour().CCS_COLOURCHECKERS[CHART_EDITION]


#: Patch names of :data:`CHART_EDITION`, row by row.
PATCH_NAMES = ("dark skin", "light skin", "blue sky", "foliage", "blue flower", "bluish green", "orange",
               "purplish blue", "moderate red", "purple", "yellow green", "orange yellow", "blue", "green", "red",
               "yellow", "magenta", "cyan", "white 9.5 (.05 D)", "neutral 8 (.23 D)", "neutral 6.5 (.44 D)",
               "neutral 5 (.70 D)", "neutral 3.5 (1.05 D)", "black 2 (1.5 D)")


def reference_srgb_linear() -> np.ndarray:
    """Reference patch values of :data:`CHART_EDITION` in linear sRGB (D65), row by row.

    Returns
    -------
    (24, 3) float64 ndarray
        Linear sRGB (no transfer function), white patch ≈ 0.88. colour-science's CIE xyY data (D50) are
        converted to XYZ and adapted to D65 with the Bradford transform; "cyan" has a slightly negative red
        (outside the sRGB gamut), which is kept.
    """
    colour = _colour()
    cc = _chart_data()
    names = tuple(cc.data.keys())
    if names != PATCH_NAMES:  # pragma: no cover (a colour-science data change)
        raise ChartError(f"colour-science {CHART_EDITION!r} patch names changed: {names}")
    XYZ = colour.xyY_to_XYZ(np.array(list(cc.data.values())))
    return colour.XYZ_to_RGB(XYZ, "sRGB", illuminant=cc.illuminant, chromatic_adaptation_transform="Bradford",
                             apply_cctf_encoding=False)


# ---------------------------------------------------------------------------------------------- geometry
def _check_corners(corners) -> np.ndarray:
    c = np.asarray(corners, dtype=np.float64)
    if c.shape != (4, 2) or not np.all(np.isfinite(c)):
        raise ChartError(f"corners must be 4 finite (row, col) points (top-left, top-right, bottom-right, "
                         f"bottom-left), got shape {c.shape}")
    # a convex quadrilateral traversed in one direction: every cross product of consecutive edges has one sign
    e = np.roll(c, -1, axis=0) - c
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    if not (np.all(cross > 0) or np.all(cross < 0)):
        raise ChartError(f"corners {c.round(1).tolist()} do not form a convex quadrilateral; give them in the "
                         "order top-left, top-right, bottom-right, bottom-left of the chart")
    return c


def _homography(corners: np.ndarray, cell_px: float = 1.0) -> np.ndarray:
    """3 × 3 homography from chart cells (u, v) × ``cell_px`` to image (x = col, y = row)."""
    import cv2

    src = np.float32([[0, 0], [COLS, 0], [COLS, ROWS], [0, ROWS]]) * np.float32(cell_px)
    return cv2.getPerspectiveTransform(src, np.float32(corners[:, ::-1]))


def patch_polygons(corners, *, margin: float = 0.2) -> np.ndarray:
    """Outlines of the 24 sampled patch areas in the image, for a napari Shapes overlay.

    Parameters
    ----------
    corners : (4, 2) array_like
        Patch grid corners (row, col), pixels: top-left, top-right, bottom-right, bottom-left.
    margin : float in [0, 0.5)
        Fraction of a cell left out on each side.

    Returns
    -------
    (24, 4, 2) float64 ndarray
        Per patch (row by row), its four corners (row, col), pixels.
    """
    import cv2

    c = _check_corners(corners)
    _check_margin(margin)
    v, u = np.divmod(np.arange(ROWS * COLS), COLS)
    lo, hi = margin, 1 - margin
    quad = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]])  # (du, dv)
    uv = np.stack([u[:, None] + quad[None, :, 0], v[:, None] + quad[None, :, 1]], axis=-1)  # (24, 4, 2)
    xy = cv2.perspectiveTransform(uv.reshape(1, -1, 2).astype(np.float64), _homography(c).astype(np.float64))
    return xy.reshape(ROWS * COLS, 4, 2)[..., ::-1]


def _check_margin(margin):
    if not 0 <= margin < 0.5:
        raise ChartError(f"margin must be in [0, 0.5) of a patch cell, got {margin}")


def detect_chart(image, *, working_width: int = 1440, refine: bool = True) -> np.ndarray:
    """Find a ColorChecker 24 in an image with colour-checker-detection's segmentation method.

    Parameters
    ----------
    image : (H, W, 3) array_like
        Linear RGB, float in [0, 1] (or integer, scaled by its dtype's maximum).
    working_width : int
        Width the detector resizes the image to.
    refine : bool
        Refine the detector's quadrilateral by a homography through the centres of the swatches it segmented
        (see Notes).

    Returns
    -------
    (4, 2) float64 ndarray
        Corners (row, col) of the patch grid in ``image`` pixels: top-left, top-right, bottom-right, bottom-left
        (oriented by the detector: the rotation whose patches are closest to the reference values).

    Raises
    ------
    ChartError
        No chart found: place its four corners by hand (:func:`patch_statistics` with ``corners``).

    Notes
    -----
    The detector segments square swatches in the image resized to ``working_width`` and fits a rectangle to
    their cluster (:func:`colour_checker_detection.segmenter_default`), which it orients against the reference
    colours (:func:`colour_checker_detection.extractor_segmentation`); clusters with an aspect ratio in
    :data:`ASPECT_RANGE` are kept. A rectangle cannot follow a perspective, so with ``refine`` the first guess
    is the convex hull of the swatches reduced to four corners (oriented like the rectangle), each segmented
    swatch centre is assigned to the grid cell it falls in (the nearest to the cell centre when two do), and
    the homography from cell centres to swatch centres (:func:`cv2.findHomography`, RANSAC) gives the corners;
    repeated with each new guess until they move < 0.05 px. At least 8 matched cells are needed, else the
    detector's rectangle is kept (and refused if only the widened aspect range accepted it). If several charts
    are found, the first one is returned.
    """
    import colour_checker_detection as ccd
    import cv2

    img = _as_rgb(image, "image")
    if img.dtype.kind in "ui":
        img = img.astype(np.float32) / np.iinfo(img.dtype).max
    img = np.clip(img, 0, 1).astype(np.float32)
    k = working_width / img.shape[1]
    work = cv2.resize(img, (working_width, max(int(round(img.shape[0] * k)), 1)), interpolation=cv2.INTER_AREA)
    settings = {**ccd.SETTINGS_SEGMENTATION_COLORCHECKER_CLASSIC, "working_width": working_width,
                "working_height": int(working_width / 1.5), "aspect_ratio_minimum": ASPECT_RANGE[0],
                "aspect_ratio_maximum": ASPECT_RANGE[1]}
    with np.errstate(invalid="ignore", divide="ignore"):  # a uniform image: the detector's 0/0, found nothing
        seg = ccd.segmenter_default(work, additional_data=True, **settings)
    found = ccd.extractor_segmentation(work, seg, additional_data=True, **settings) if len(seg.rectangles) else ()
    not_found = (f"no ColorChecker found in the {img.shape[1]}×{img.shape[0]} image; click its four corners "
                 "(top-left, top-right, bottom-right, bottom-left)")
    if not found:
        raise ChartError(not_found)
    q = np.asarray(found[0].quadrilateral, dtype=np.float64)  # (x, y), working pixels
    # sample_colour_checker maps q[0..3] onto the rectangle's (W, 0), (W, H), (0, H), (0, 0)
    corners_xy = q[[3, 0, 1, 2]]
    if refine and len(seg.swatches):
        swatches = np.asarray(seg.swatches, dtype=np.float64).reshape(-1, 4, 2)
        hull = _hull_quadrilateral(swatches, corners_xy)
        refined = _refine_corners(corners_xy if hull is None else hull, swatches.mean(axis=1))
        if refined is not None:
            corners_xy = refined
        elif not 1.35 < _aspect(corners_xy) < 1.65:  # accepted only by the widened range, and unconfirmed
            raise ChartError(not_found)
    corners = corners_xy[:, ::-1] / k
    if (wrong := _implausible(img, corners)) is not None:
        raise ChartError(f"a chart-like pattern was found at corners {corners.round(1).tolist()} but {wrong}; "
                         "click its four corners (top-left, top-right, bottom-right, bottom-left)")
    return corners


def _implausible(img: np.ndarray, corners: np.ndarray) -> str | None:
    """Why the patches at ``corners`` are not a ColorChecker's, or None (a wrong placement is worse than none).

    For any camera and white balance: the neutral row (patches 19–24) darkens in every channel, and brightness
    ranks like the reference's (Spearman ρ ≥ 0.9: 1.0 placed right, 0.15–0.88 a cell or more off).
    """
    from scipy.stats import spearmanr

    try:
        values = patch_statistics(img, corners).values
    except ChartError:
        return "its corners lie outside the image"
    if not np.all(np.diff(values[18:24], axis=0) < 0):
        return "its neutral row (white to black) does not darken patch by patch"
    lum = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 luminance weights, only for ranking
    rho = spearmanr(values @ lum, reference_srgb_linear() @ lum).statistic
    if not rho >= 0.9:
        return f"its patches' brightness does not rank like a ColorChecker's (Spearman rho {rho:.2f} < 0.9)"
    return None


def _aspect(quad_xy: np.ndarray) -> float:
    sides = np.linalg.norm(quad_xy - np.roll(quad_xy, -1, axis=0), axis=1)
    return float((sides[0] + sides[2]) / max(sides[1] + sides[3], 1e-9))


def _hull_quadrilateral(swatches: np.ndarray, rough_xy: np.ndarray) -> np.ndarray | None:
    """The four corners (x, y) of the convex hull of the swatches inside the detector's rectangle, in the order of
    ``rough_xy`` (the rectangle's corners); None when the hull does not reduce to a quadrilateral."""
    import cv2

    c = rough_xy.mean(axis=0)
    around = ((rough_xy - c) * 1.15 + c).astype(np.float32).reshape(-1, 1, 2)
    inside = [cv2.pointPolygonTest(around, tuple(map(float, s.mean(axis=0))), False) >= 0 for s in swatches]
    if sum(inside) < 8:
        return None
    hull = cv2.convexHull(swatches[np.array(inside)].reshape(-1, 2).astype(np.float32))
    perimeter = cv2.arcLength(hull, True)
    for eps in np.linspace(0.005, 0.1, 20):  # fewest vertices with the least simplification
        q = cv2.approxPolyDP(hull, float(eps) * perimeter, True).reshape(-1, 2).astype(np.float64)
        if len(q) <= 4:
            break
    if len(q) != 4:
        return None
    i0 = int(np.argmin(np.linalg.norm(q - rough_xy[0], axis=1)))
    ways = (np.roll(q, -i0, axis=0), np.roll(q[::-1], -(3 - i0), axis=0))  # both senses, starting at rough_xy[0]
    return min(ways, key=lambda o: float(np.linalg.norm(o - rough_xy, axis=1).sum()))


def _refine_corners(corners_xy: np.ndarray, centres_xy: np.ndarray, iterations: int = 5) -> np.ndarray | None:
    """Corners (x, y) from the homography of cell centres onto the swatch centres that fall in them, repeated
    with each new guess (RANSAC drops swatches assigned to the wrong cell); None when fewer than 8 swatches
    confirm the grid."""
    import cv2

    grid = np.float64([[[0, 0], [COLS, 0], [COLS, ROWS], [0, ROWS]]])
    confirmed = None
    for _ in range(iterations):
        H = cv2.getPerspectiveTransform(np.float32(grid[0]), np.float32(corners_xy))
        uv = cv2.perspectiveTransform(centres_xy[None], np.linalg.inv(H).astype(np.float64))[0]
        cell = np.floor(uv)
        off = np.abs(uv - cell - 0.5).max(axis=1)
        idx = np.where((cell[:, 0] >= 0) & (cell[:, 0] < COLS) & (cell[:, 1] >= 0) & (cell[:, 1] < ROWS),
                       cell[:, 1] * COLS + cell[:, 0], -1)
        order = np.lexsort((off, idx))  # per cell, the swatch nearest its centre first
        first = order[np.r_[True, idx[order][1:] != idx[order][:-1]]]
        keep = first[idx[first] >= 0]
        if len(keep) < 8:
            break
        G, inliers = cv2.findHomography(cell[keep] + 0.5, centres_xy[keep], cv2.RANSAC, 3.0)
        if G is None or inliers.sum() < 8:
            break
        new = cv2.perspectiveTransform(grid, G)[0]
        moved = np.abs(new - corners_xy).max()
        corners_xy = confirmed = new
        if moved < 0.05:
            break
    return confirmed


# ---------------------------------------------------------------------------------------------- sampling
@dataclass(frozen=True, eq=False)
class PatchStatistics:
    """Robust values of the 24 patches of one image.

    Parameters
    ----------
    values : (24, C) float64 ndarray
        Per patch and channel, the median or trimmed mean, image units.
    spread : (24, C) float64 ndarray
        Robust standard deviation (1.4826 × median absolute deviation), image units.
    saturated_fraction : (24,) float64 ndarray
        Fraction of sampled pixels with any channel at ≥ 98 % of the saturation level (0 without a level).
    n_pixels : int
        Pixels sampled per patch.
    corners : (4, 2) float64 ndarray
        Corners (row, col) the patches were sampled from.
    margin : float
    statistic : str
    """

    values: np.ndarray
    spread: np.ndarray
    saturated_fraction: np.ndarray
    n_pixels: int
    corners: np.ndarray
    margin: float
    statistic: str

    @property
    def saturated(self) -> np.ndarray:
        """(24,) bool: more than :data:`MAX_SATURATED_FRACTION` of the patch is saturated."""
        return self.saturated_fraction > MAX_SATURATED_FRACTION


def _as_rgb(image, name: str) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ChartError(f"{name} must be (H, W, 3) RGB, got shape {img.shape}")
    if img.dtype.kind == "f" and not np.all(np.isfinite(img)):
        raise ChartError(f"{name} contains NaN or inf")
    return img


def patch_statistics(image, corners, *, margin: float = 0.2, statistic: str = "median",
                     saturation_level: float | None = None, cell_px: int = 32) -> PatchStatistics:
    """Sample the 24 patches: perspective-warp the chart to a 4 × 6 grid and take robust statistics.

    Parameters
    ----------
    image : (H, W, C) array_like
        Linear image (camera counts or float), any number of channels.
    corners : (4, 2) array_like
        Patch grid corners (row, col), pixels: top-left, top-right, bottom-right, bottom-left (see module).
    margin : float in [0, 0.5)
        Fraction of each cell left out on every side.
    statistic : {"median", "trimmed_mean"}
        Per patch and channel: the median, or the mean of the central 80 % (10 % trimmed each side).
    saturation_level : float, optional
        Sensor saturation value; default: the dtype maximum for integer images, none for float images.
    cell_px : int
        Side of one cell in the rectified chart, pixels (≥ 8).

    Returns
    -------
    PatchStatistics

    Notes
    -----
    The chart is rectified with :func:`cv2.warpPerspective` (bilinear) from the homography of the corners; the
    saturation test uses a nearest-neighbour warp of the saturated pixels, so an interpolated edge does not hide
    a saturated pixel.
    """
    import cv2
    from scipy import stats

    img = np.asarray(image)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3:
        raise ChartError(f"image must be (H, W) or (H, W, C), got shape {img.shape}")
    c = _check_corners(corners)
    _check_margin(margin)
    if statistic not in _STATISTICS:
        raise ChartError(f"statistic {statistic!r} is unknown; choose one of {list(_STATISTICS)}")
    if int(cell_px) < 8:
        raise ChartError(f"cell_px must be at least 8, got {cell_px}")
    cell = int(cell_px)
    h, w = img.shape[:2]
    if c[:, 0].min() < -0.5 or c[:, 1].min() < -0.5 or c[:, 0].max() > h - 0.5 or c[:, 1].max() > w - 0.5:
        raise ChartError(f"corners {c.round(1).tolist()} lie outside the {h}×{w} image")
    if saturation_level is None and img.dtype.kind in "ui":
        saturation_level = float(np.iinfo(img.dtype).max)
    size = (COLS * cell, ROWS * cell)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    H = _homography(c, cell)  # rectified chart -> image: with WARP_INVERSE_MAP, cv2 samples the image there
    rect = np.stack([cv2.warpPerspective(np.ascontiguousarray(img[..., k], dtype=np.float32), H, size, flags=flags)
                     for k in range(img.shape[2])], axis=-1)
    lo, hi = int(round(margin * cell)), cell - int(round(margin * cell))
    blocks = rect.reshape(ROWS, cell, COLS, cell, -1)[:, lo:hi, :, lo:hi].transpose(0, 2, 1, 3, 4)
    samples = blocks.reshape(ROWS * COLS, -1, img.shape[2]).astype(np.float64)  # (24, n, C)
    if statistic == "median":
        values = np.median(samples, axis=1)
    else:
        values = stats.trim_mean(samples, 0.1, axis=1)
    spread = 1.4826 * np.median(np.abs(samples - np.median(samples, axis=1, keepdims=True)), axis=1)
    sat_frac = np.zeros(ROWS * COLS)
    if saturation_level is not None:
        sat = np.any(img >= 0.98 * saturation_level, axis=2).astype(np.uint8)
        sat_rect = cv2.warpPerspective(sat, H, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
        sb = sat_rect.reshape(ROWS, cell, COLS, cell)[:, lo:hi, :, lo:hi].transpose(0, 2, 1, 3)
        sat_frac = sb.reshape(ROWS * COLS, -1).mean(axis=1)
    return PatchStatistics(values, spread, sat_frac, samples.shape[1], c, float(margin), statistic)


def _check_patches(values, name: str) -> np.ndarray:
    v = np.asarray(getattr(values, "values", values), dtype=np.float64)
    if v.shape != (ROWS * COLS, 3):
        raise ChartError(f"{name} must hold 24 patches × 3 channels (R, G, B), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ChartError(f"{name} contains NaN or inf")
    return v



# ---------------------------------------------------------------------------------------------- synthetic
def render_chart(shape, corners, *, patch_rgb=None, background=(0.35, 0.35, 0.35), frame=0.02,
                 gap: float = 0.16, border: float = 0.35, supersample: int = 3) -> np.ndarray:
    """Synthetic image of a ColorChecker 24 seen under a perspective (for tests and demos).

    Parameters
    ----------
    shape : (H, W)
    corners : (4, 2) array_like
        Patch grid corners (row, col), pixels (see module).
    patch_rgb : (24, 3) array_like, optional
        Linear colour of each patch; default :func:`reference_srgb_linear`.
    background, frame : float or (3,)
        Linear colour around the chart and of its dark frame (between the patches and around them).
    gap : float
        Dark gap between neighbouring patches, fraction of a cell.
    border : float
        Width of the frame around the patch grid, fraction of a cell.
    supersample : int
        Rendered at ``supersample`` × the resolution and area-averaged down (anti-aliased edges).

    Returns
    -------
    (H, W, 3) float32 ndarray
    """
    import cv2

    c = _check_corners(corners)
    rgb = reference_srgb_linear() if patch_rgb is None else _check_patches(patch_rgb, "patch_rgb")
    cell, ss = 40, max(int(supersample), 1)
    b = int(round(border * cell))
    tex = np.empty((ROWS * cell + 2 * b, COLS * cell + 2 * b, 3), np.float32)
    tex[:] = np.broadcast_to(np.asarray(frame, np.float32), 3)
    g = int(round(gap * cell / 2))
    for i in range(ROWS * COLS):  # 24 rectangles: a loop over patches, not pixels
        v, u = divmod(i, COLS)
        tex[b + v * cell + g:b + (v + 1) * cell - g, b + u * cell + g:b + (u + 1) * cell - g] = rgb[i]
    src = np.float32([[b, b], [b + COLS * cell, b], [b + COLS * cell, b + ROWS * cell], [b, b + ROWS * cell]])
    dst = np.float32((c[:, ::-1] + 0.5) * ss - 0.5)  # pixel centres of the supersampled grid
    H = cv2.getPerspectiveTransform(src, dst)
    h, w = int(shape[0]), int(shape[1])
    bg = np.broadcast_to(np.asarray(background, np.float32), 3)
    big = np.stack([cv2.warpPerspective(np.ascontiguousarray(tex[..., k]), H, (w * ss, h * ss),
                                        flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                        borderValue=float(bg[k])) for k in range(3)], axis=-1)
    return cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
