"""Register our height map to a reference device's height map (thesis §4.7.1: markers, interpolation, ICP).

The reference (e.g. PRIMOS on a replica) has its own pixel size, a smaller field, an unknown offset and
rotation, a tilt and a piston. :func:`register` finds the 3D similarity transform that puts the reference's
points onto our surface, in two steps:

1. **Coarse** (:data:`COARSE_METHODS`): ``"auto"`` (default) — log-polar, plus the sweep below when the
   log-polar candidates find no clear NCC peak; ``"logpolar"`` — both maps are resampled to a common mm grid and
   high-passed; rotation and scale come from phase correlation of the log-polar Fourier magnitudes [3]_
   (``skimage.transform.warp_polar`` + ``skimage.registration.phase_cross_correlation``), the translation and the
   180° ambiguity from normalised cross-correlation (``skimage.feature.match_template``) of the rotated
   reference inside our map; ``"sweep"`` — the same NCC over a grid of angles (slower, no spectral
   assumption); ``"markers"`` — a least-squares similarity (``skimage.transform.SimilarityTransform``) from ≥ 3
   user-placed marker pairs, as the thesis did with markers at the replica border.
2. **ICP** (:data:`ICP_METHODS`) on the 3D point clouds (``scipy.spatial.cKDTree``): ``"point_to_plane"``
   (Chen & Medioni [2]_, linearised as in Low [4]_; default, it slides along a nearly flat skin surface) or
   ``"point_to_point"`` (Besl & McKay [1]_, closed-form similarity by Umeyama's method via skimage), rigid 6-DoF
   or with a uniform scale. It reports iterations, final RMS and a ``converged`` flag. With ``icp_highpass_mm``
   it matches the texture of the surface both maps share (form removed) and fits tilt and piston on the full
   heights afterwards: for maps whose form changed (a re-imaged zone whose relief is shallower).

Frame: planar coordinates of a map with pixel size ``px`` are ``x = col·px``, ``y = −row·px`` (mm; x right,
y up, the project's camera frame), ``z`` the height (mm); markers are given as napari world coordinates
``(row·px, col·px)`` of each map. The transform maps *reference* points into *our* frame.

Public objects
--------------
Registration      the transform (rotation_deg, scale, shift_mm, tilt, 4×4 matrix), ICP report, resampling.
register          coarse + ICP registration of a reference height map onto ours.
RegistrationError raised for bad input; a non-converged registration is flagged (``converged=False``).
COARSE_METHODS, ICP_METHODS   the registries.

References
----------
.. [1] P. J. Besl, N. D. McKay, "A method for registration of 3-D shapes", IEEE TPAMI 14(2), 239-256, 1992.
       :doi:`10.1109/34.121791`
.. [2] Y. Chen, G. Medioni, "Object modelling by registration of multiple range images", Image and Vision
       Computing 10(3), 145-155, 1992. :doi:`10.1016/0262-8856(92)90066-C`
.. [3] B. S. Reddy, B. N. Chatterji, "An FFT-based technique for translation, rotation, and scale-invariant
       image registration", IEEE TIP 5(8), 1266-1271, 1996. :doi:`10.1109/83.506761`
.. [4] K.-L. Low, "Linear least-squares optimization for point-to-plane ICP surface registration", TR04-004,
       UNC Chapel Hill, 2004.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import registration_coarse as _coarse
from . import registration_texture as _texture
from .registration_coarse import COARSE_METHODS, RegistrationError, check_height_map, planar_points
from .registration_coarse import affine as _affine

__all__ = ["COARSE_METHODS", "ICP_METHODS", "Registration", "RegistrationError", "register"]


@dataclass(frozen=True, eq=False)
class Registration:
    """A reference → ours 3D similarity transform and how it was found.

    Parameters
    ----------
    matrix : (4, 4) float64 ndarray
        Homogeneous transform of reference points ``(x, y, z)`` mm into our frame:
        ``X_ours = R·diag(s, s, 1)·X_ref + t``. The scale is lateral only (a pixel-size error of either device);
        heights are never rescaled, since their amplitude is what the validation measures.
    converged : bool
        The ICP met its convergence criteria within ``max_iterations`` with enough overlap.
    rms_mm : float
        Final ICP residual RMS (point-to-plane or point-to-point distance of the inlier pairs), mm; on the full
        heights also when the ICP matched their texture (``icp_highpass_mm``).
    iterations : int
        ICP iterations run.
    overlap : float
        Fraction of the reference's sampled points that found a partner on our surface.
    coarse : str
        Coarse method used; ``coarse_score`` its NCC peak (markers: −RMS of the marker residuals, mm).
    message : str
        Why it did not converge (empty when it did).
    """

    matrix: np.ndarray
    converged: bool
    rms_mm: float
    iterations: int
    overlap: float
    coarse: str
    coarse_score: float
    message: str = ""

    @property
    def scale(self) -> float:
        """Lateral scale ``s`` (reference mm → our mm)."""
        return float(np.sqrt(np.linalg.det(self.matrix[:3, :3])))

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation part ``R``."""
        return self.matrix[:3, :3] @ np.diag([1 / self.scale, 1 / self.scale, 1.0])

    @property
    def rotation_deg(self) -> float:
        """In-plane rotation about z, degrees, counter-clockwise seen from the camera (x right, y up)."""
        r = self.rotation
        return float(np.degrees(np.arctan2(r[1, 0], r[0, 0])))

    @property
    def tilt_deg(self) -> float:
        """Angle between the reference's z axis and ours after the transform, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.rotation[2, 2], -1.0, 1.0))))

    @property
    def shift_mm(self) -> tuple[float, float]:
        """(x, y) translation, mm: where the reference's origin (its first pixel) lies in our frame."""
        return float(self.matrix[0, 3]), float(self.matrix[1, 3])

    def apply(self, points) -> np.ndarray:
        """Map (N, 3) reference points (x, y, z mm) into our frame."""
        return _affine(self.matrix, np.asarray(points, dtype=np.float64))

    def apply_inverse(self, points) -> np.ndarray:
        """Map (N, 3) points of our frame into the reference frame."""
        return _affine(np.linalg.inv(self.matrix), np.asarray(points, dtype=np.float64))

    def resample(self, height, reference, *, pixel_size_mm: float, reference_pixel_size_mm: float,
                 order: int = 3) -> np.ndarray:
        """Our ``height`` on the reference's grid, in the reference's frame (compare pixel by pixel).

        Each reference point ``X`` maps to ``T(X)`` in our frame; our height is interpolated there
        (``scipy.ndimage.map_coordinates``, spline ``order``; NaN where any neighbour is NaN or outside our map),
        and the vertical gap ``h(T(X)) − T(X)_z`` goes back to the reference frame along its z axis:
        ``z_ref + gap·R_zz`` (first order in the small tilt; the reference's own noise cancels).

        Parameters
        ----------
        height : (H, W) array_like
            Our height, mm, NaN outside its mask.
        reference : (Hr, Wr) array_like
            Reference height, mm, NaN where invalid.
        pixel_size_mm, reference_pixel_size_mm : float
        order : int
            Spline order of the interpolation (1 bilinear … 3 cubic).

        Returns
        -------
        (Hr, Wr) float32 ndarray
            Our height on the reference grid, mm; NaN where not comparable.
        """
        return self.resampler(reference, pixel_size_mm=pixel_size_mm,
                              reference_pixel_size_mm=reference_pixel_size_mm, order=order)(height)

    def resampler(self, reference, *, pixel_size_mm: float, reference_pixel_size_mm: float, order: int = 3):
        """:meth:`resample` as a function ``height → height on the reference grid`` that computes the sample
        positions once (many channels of one subject share them)."""
        from scipy import ndimage

        ref = check_height_map(reference, "reference")
        ps = _coarse.check_pixel_size(pixel_size_mm, "pixel_size_mm")
        rps = _coarse.check_pixel_size(reference_pixel_size_mm, "reference_pixel_size_mm")
        if order not in range(6):
            raise RegistrationError(f"order must be a spline order 0-5, got {order!r}")
        pts = planar_points(ref, rps, valid_only=False)
        ref_ok = np.isfinite(pts[:, 2])
        q = self.apply(np.nan_to_num(pts))
        rows, cols = -q[:, 1] / ps, q[:, 0] / ps
        r0, c0 = int(max(np.floor(rows.min()) - 4, 0)), int(max(np.floor(cols.min()) - 4, 0))
        factor = self.rotation[2, 2]

        def resample(height) -> np.ndarray:
            h = check_height_map(height, "height")
            r1, c1 = int(np.ceil(rows.max())) + 5, int(np.ceil(cols.max())) + 5
            crop = h[r0:r1, c0:c1]  # only the footprint: the spline prefilter is the costly step
            coords = np.stack([rows - r0, cols - c0])
            valid = np.isfinite(crop)
            # NaN would spread through the spline prefilter: fill, then cut by the interpolated mask
            inside = ndimage.map_coordinates(valid.astype(np.float32), coords, order=1, cval=0.0) > 0.999
            hs = ndimage.map_coordinates(_coarse.fill_nan(crop), coords, order=order, mode="nearest")
            out = ref.ravel() + (hs - q[:, 2]) * factor
            out[~inside | ~ref_ok] = np.nan
            return out.reshape(ref.shape).astype(np.float32)

        return resample

    def napari_transform(self, reference_pixel_size_mm: float) -> dict:
        """``scale``, ``rotate`` (deg), ``translate`` for a napari layer of the reference over ours.

        Our layer has ``scale=(px, px)`` and no translation (world = ``(row·px, col·px)`` mm). napari composes
        ``world = translate + R(rotate)·diag(scale)·index``; the tilt is not drawn.
        """
        rps = _coarse.check_pixel_size(reference_pixel_size_mm, "reference_pixel_size_mm")
        L = self.matrix[:2, :2]  # the planar part: the nearest similarity of it (tilt foreshortening ≈ 1e-4)
        s = float(np.sqrt(abs(np.linalg.det(L)))) * rps
        angle = float(np.degrees(np.arctan2(L[1, 0] - L[0, 1], L[0, 0] + L[1, 1])))
        return {"scale": (s, s), "rotate": angle,
                "translate": (-float(self.matrix[1, 3]), float(self.matrix[0, 3]))}

    def to_dict(self) -> dict:
        """JSON-ready record (the matrix as nested lists) with the derived rotation, scale, shift and tilt."""
        d = asdict(self)
        d["matrix"] = self.matrix.tolist()
        d.update(rotation_deg=self.rotation_deg, scale=self.scale, shift_mm=list(self.shift_mm),
                 tilt_deg=self.tilt_deg)
        return d


# ------------------------------------------------------------------------------------------------- ICP
def _solve_point_to_plane(p, q, n, with_scale: bool) -> np.ndarray:
    """Linearised point-to-plane step about the centroid (Low 2004, eq. 7), plus a column ``x·n_x + y·n_y`` for
    the lateral scale: ``p ← c + R·diag(s, s, 1)·(p − c) + t`` with ``s = 1 + ds``."""
    from scipy.spatial.transform import Rotation

    c = p.mean(axis=0)
    pc = p - c
    cols = [np.cross(pc, n), n] + ([(pc[:, 0] * n[:, 0] + pc[:, 1] * n[:, 1])[:, None]] if with_scale else [])
    A = np.hstack(cols)
    b = -np.einsum("ij,ij->i", p - q, n)
    x = np.linalg.solve(A.T @ A, A.T @ b)  # normal equations: 6-7 unknowns, well conditioned about the centroid
    s = 1.0 + (x[6] if with_scale else 0.0)
    R = Rotation.from_rotvec(x[:3]).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R @ np.diag([s, s, 1.0])
    T[:3, 3] = c + x[3:6] - T[:3, :3] @ c
    return T


def _solve_point_to_point(p, q, n, with_scale: bool) -> np.ndarray:
    """Closed-form best rigid transform of paired points (Umeyama 1991 inside skimage's ``from_estimate``)."""
    from skimage.transform import EuclideanTransform

    if with_scale:
        raise RegistrationError("icp='point_to_point' is rigid (a closed-form similarity would rescale the "
                                "heights too); pass with_scale=False or use icp='point_to_plane'")
    tf = EuclideanTransform.from_estimate(p, q)
    if not tf:
        raise RegistrationError("point-to-point ICP: degenerate point pairs (all collinear?)")
    return np.asarray(tf.params)


#: ICP variants: name → solver ``(source (N, 3), target (N, 3), target normals (N, 3), with_scale) → (4, 4)``.
ICP_METHODS = {"point_to_plane": _solve_point_to_plane, "point_to_point": _solve_point_to_point}


def _pairs(tree, p, tgt, max_lateral_mm: float):
    """Nearest target of each point and which pairs count: ``(idx, ok)``."""
    dist, idx = tree.query(p, workers=-1)
    ok = np.hypot(*(p[:, :2] - tgt[idx, :2]).T) < max_lateral_mm  # beyond our surface's border otherwise
    if ok.any():  # trim outlier pairs (occlusions, artefacts): 3 × the median distance
        ok &= dist <= 3.0 * np.median(dist[ok]) + 1e-12
    return idx, ok


def _rms(p, q, n, method: str) -> float:
    res = np.einsum("ij,ij->i", p - q, n) if method == "point_to_plane" else np.linalg.norm(p - q, axis=1)
    return float(np.sqrt(np.mean(res * res)))


def _residual(T, src, height, ps: float, method: str) -> tuple[float, float]:
    """``(rms, overlap)`` of the ICP's pairing and residual for ``src`` placed by ``T`` on our ``height``."""
    from scipy.spatial import cKDTree

    p = _affine(T, src)
    tgt, tgt_n = _coarse.target_cloud(height, ps, p, margin_mm=5 * ps)
    if tgt.shape[0] < 10:
        return np.nan, 0.0
    idx, ok = _pairs(cKDTree(tgt), p, tgt, 2.0 * ps)
    return (_rms(p[ok], tgt[idx[ok]], tgt_n[idx[ok]], method) if ok.sum() >= 10 else np.nan), float(ok.mean())


def _icp(src, tgt, tgt_n, T0, *, method, with_scale, max_iterations, tol_mm, max_lateral_mm, min_overlap):
    """Iterate pair → trim → solve; returns ``(T, converged, rms, iterations, overlap, message)``."""
    from scipy.spatial import cKDTree

    tree = cKDTree(tgt)
    solve = ICP_METHODS[method]
    T, rms, overlap, message = T0.copy(), np.inf, 0.0, ""
    lo, hi = src.min(axis=0), src.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    history = [T]
    for it in range(1, max_iterations + 1):
        p = _affine(T, src)
        idx, ok = _pairs(tree, p, tgt, max_lateral_mm)
        overlap = float(ok.mean())
        if overlap < min_overlap or ok.sum() < 10:
            return T, False, rms, it, overlap, (f"only {overlap:.0%} of the reference overlaps our map after "
                                                f"{it} iteration(s) (need {min_overlap:.0%}); the coarse "
                                                "registration is probably wrong: place markers")
        pp, qq, nn = p[ok], tgt[idx[ok]], tgt_n[idx[ok]]
        dT = solve(pp, qq, nn, with_scale)
        T = dT @ T
        history.append(T)
        rms = _rms(pp, qq, nn, method)
        # largest displacement of the reference's bounding box by the last update, or by the last two (nearest
        # neighbours on a grid can switch back and forth: a 2-cycle whose two states are both the answer)
        moved = [np.abs(_affine(T, corners) - _affine(prev, corners)).max() for prev in history[-3:-1]]
        if min(moved) < tol_mm:
            return T, True, rms, it, overlap, message
    return T, False, rms, max_iterations, overlap, (f"ICP did not converge in {max_iterations} iterations "
                                                    f"(last update above tol_mm={tol_mm:g} mm)")


def register(height, reference, *, pixel_size_mm: float, reference_pixel_size_mm: float,
             coarse: str = "auto", markers=None, icp: str = "point_to_plane", with_scale: bool = True,
             max_iterations: int = 100, tol_mm: float | None = None, max_points: int = 20000,
             min_overlap: float = 0.5, min_ncc: float = 0.25, angle_step_deg: float = 3.0,
             max_rms_ratio: float = 0.6, max_scale_change: float = 0.1,
             max_rotation_deg: float | None = None, icp_highpass_mm: float | None = None) -> Registration:
    """Register a reference height map (other device, smaller field) onto our height map.

    Parameters
    ----------
    height : (H, W) array_like
        Our (moving) height, mm, NaN outside its mask.
    reference : (Hr, Wr) array_like
        Reference height, mm, NaN where invalid; it may be rotated, shifted, tilted and noisy.
    pixel_size_mm, reference_pixel_size_mm : float
        Pixel sizes of the two maps, mm (> 0).
    coarse : {"auto", "logpolar", "sweep", "markers"}
        Coarse method (:data:`COARSE_METHODS`); ``"auto"`` runs the log-polar estimate and adds the full angle
        sweep when that finds no clear NCC peak; ``markers`` requires ``markers``.
    markers : (ref (N, 2), ours (N, 2)) pair of array_like, optional
        Marker positions, napari world coordinates ``(row·px, col·px)`` mm of each map, N ≥ 3. Passing markers
        selects ``coarse="markers"``.
    icp : {"point_to_plane", "point_to_point"}
        ICP variant (:data:`ICP_METHODS`).
    with_scale : bool
        Estimate a lateral scale as well (7 DoF; e.g. a slightly wrong pixel size). Point-to-plane only.
    max_iterations : int
        ICP iteration limit.
    tol_mm : float, optional
        Convergence: the last update moved no reference point by more than this (default: our pixel size/100).
    max_points : int
        The reference is subsampled on a regular grid to at most this many ICP points.
    min_overlap : float
        Fraction of the reference points that must find a partner on our surface, in (0, 1].
    min_ncc : float
        A coarse NCC peak below this means "no clear match": flagged, ICP not run.
    angle_step_deg : float
        Angle grid of ``coarse="sweep"`` and of the refinement around the log-polar estimate, degrees.
    max_rms_ratio : float
        A converged ICP whose residual RMS exceeds this fraction of the reference's own plane-removed height RMS
        is flagged (two unrelated skin patches fit at a ratio near 1; a true match at the PS error level).
    max_scale_change : float
        A lateral scale further than this from 1 is flagged (pixel sizes are known to a few per cent).
    max_rotation_deg : float, optional
        The coarse search tries only rotations within ±this, degrees (:func:`~.registration_coarse.coarse_register`);
        default every angle.
    icp_highpass_mm : float or None
        The ICP matches the texture: both maps minus their Gaussian mean of σ this (mm; at most the reference's
        shorter side / 10) over their common surface (:func:`~.registration_texture.common_highpass`); the tilt
        and piston are then fitted on the full heights, the lateral transform kept
        (:func:`~.registration_texture.fit_vertical`). On the full heights a change of the form between the maps
        (a relief 20 % shallower whose 0.35 mm form dominates its 27 µm texture) is fitted by sliding or
        stretching laterally: a lateral scale 1.118 = 1/√0.8, or an ICP that never settles. Default ``None``: the
        ICP on the full heights, better when one map's fine texture is blurred (a red-channel PS map against a
        reference: 0.1-0.3° off on the full heights, 0.25-0.65° on the texture); the study comparison uses 0.5.

    Returns
    -------
    Registration
        Check ``converged``; a non-converged registration carries the reason in ``message``.

    Raises
    ------
    RegistrationError
        Bad input (shapes, pixel sizes, method names, fewer than 3 markers, no valid pixels).
    """
    h = check_height_map(height, "height")
    ref = check_height_map(reference, "reference")
    ps = _coarse.check_pixel_size(pixel_size_mm, "pixel_size_mm")
    rps = _coarse.check_pixel_size(reference_pixel_size_mm, "reference_pixel_size_mm")
    if markers is not None:
        coarse = "markers"
    if icp not in ICP_METHODS:
        raise RegistrationError(f"icp={icp!r} is unknown; valid methods are {', '.join(ICP_METHODS)}")
    if icp == "point_to_point" and with_scale:
        raise RegistrationError("icp='point_to_point' is rigid; pass with_scale=False or use icp='point_to_plane'")
    if not 0 < min_overlap <= 1:
        raise RegistrationError(f"min_overlap must be in (0, 1], got {min_overlap}")
    if int(max_iterations) < 1:
        raise RegistrationError(f"max_iterations must be ≥ 1, got {max_iterations}")
    tol = ps / 100.0 if tol_mm is None else float(tol_mm)
    h_mm = icp_highpass_mm
    if h_mm is not None and (isinstance(h_mm, bool) or not isinstance(h_mm, (int, float)) or not h_mm > 0):
        raise RegistrationError(f"icp_highpass_mm must be > 0 mm or None, got {icp_highpass_mm!r}")
    M2, score = _coarse.coarse_register(h, ref, pixel_size_mm=ps, reference_pixel_size_mm=rps, method=coarse,
                                        markers=markers, angle_step_deg=angle_step_deg,
                                        max_rotation_deg=max_rotation_deg)
    full_h, full_ref = h, ref
    sigma = None if icp_highpass_mm is None else min(float(icp_highpass_mm), min(ref.shape) * rps / 10)
    if sigma is not None:
        h, ref = _texture.common_highpass(h, ref, M2, ps, rps, sigma)
    src = planar_points(ref, rps, valid_only=True, max_points=max_points)
    # the coarse 2D similarity + the piston as the ICP's start
    T0 = np.eye(4)
    T0[:2, :2], T0[:2, 3] = M2[:2, :2], M2[:2, 2]
    if coarse != "markers" and score < min_ncc:
        return Registration(T0, False, np.nan, 0, 0.0, coarse, score,
                            f"coarse registration ({coarse}) found no clear match (NCC {score:.2f} < min_ncc "
                            f"{min_ncc}); place ≥ 3 marker pairs or try another coarse method")
    tgt, tgt_n = _coarse.target_cloud(h, ps, _affine(T0, src), margin_mm=0.1 * np.ptp(src[:, 0]) + 5 * ps)
    if tgt.shape[0] < 10:
        return Registration(T0, False, np.nan, 0, 0.0, coarse, score,
                            "the coarse position of the reference lies outside our map; place markers")
    T0[2, 3] = np.nanmedian(tgt[:, 2]) - np.nanmedian((src @ T0[:3, :3].T)[:, 2])
    T, ok, rms, it, overlap, msg = _icp(src, tgt, tgt_n, T0, method=icp, with_scale=with_scale,
                                        max_iterations=int(max_iterations), tol_mm=tol, max_lateral_mm=2.0 * ps,
                                        min_overlap=min_overlap)
    if icp_highpass_mm is not None and ok:  # tilt and piston from the full heights; their residual and relief
        src = planar_points(full_ref, rps, valid_only=True, max_points=max_points)
        T = _texture.fit_vertical(T, src, full_h, ps)
        rms, overlap = _residual(T, src, full_h, ps, icp)
        if not (np.isfinite(rms) and overlap >= min_overlap):  # the vertical fit moved it off our map
            ok, msg = False, (f"only {overlap:.0%} of the reference overlaps our map after the tilt and piston "
                              f"fit on the full heights (min_overlap {min_overlap:.0%}); place markers")
    A = np.column_stack([np.ones(len(src)), src[:, :2]])
    z = src[:, 2] - A @ np.linalg.lstsq(A, src[:, 2], rcond=None)[0]
    relief = float(np.sqrt(np.mean(z * z)))  # the reference's own plane-removed RMS: the scale of a "bad fit"
    reg = Registration(T, bool(ok), rms, it, overlap, coarse, score, msg)
    if ok and rms > max_rms_ratio * relief:
        msg = (f"ICP settled on a poor fit: residual RMS {rms * 1000:.1f} µm is {rms / relief:.2f} of the "
               f"reference's relief RMS {relief * 1000:.1f} µm (max_rms_ratio {max_rms_ratio}): probably the wrong "
               "place or another surface; place markers")
    elif ok and abs(reg.scale - 1) > max_scale_change:
        msg = (f"ICP settled on a lateral scale {reg.scale:.3f} (more than max_scale_change {max_scale_change} "
               "from 1): check both pixel sizes, or place markers")
    else:
        return reg
    return Registration(T, False, rms, it, overlap, coarse, score, msg)
