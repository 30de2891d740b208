"""Skin-like height fields for the independent physics bench (issue 13), with their exact truth.

The mesh IS the height field: heights are evaluated on a vertex grid ``subdiv`` times finer than the pixels
(vertex lines on every pixel boundary), two flat triangles per grid cell. Nothing is interpolated or smoothed
afterwards, so the rendered surface and the truth are the same object:

- ``height_mm`` (H, W): the height of the vertex at each pixel centre (``subdiv`` is even, so every pixel
  centre is a vertex);
- ``normals`` (H, W, 3): the normalised mean of the unit normals of the 2·subdiv² triangles inside the pixel,
  computed from the triangles' exact vertices. All triangles of a pixel have the same xy area, so this is the
  area-weighted mean normal, which is exactly what an orthographic Lambertian pixel integrates (its radiance
  is linear in the normal wherever no point of the pixel faces away from the light): least-squares PS on a
  render without interreflection must recover it up to Monte-Carlo noise.

Frames: camera frame x right, y up, z toward the camera; row 0 of every (H, W) array is the top of the image
(largest y). The grid extends ``margin_px`` pixels beyond the view on each side, so the visible patch is
surrounded by more of the same surface (interreflection and subsurface light come from outside the view too).

Families (``FAMILIES``), all parametrised by a seed:

- ``cross``: crossing V grooves and U (raised-cosine) grooves at 50–90° to each other, on a faint texture;
- ``forehead``: four or five near-parallel, slightly wavy lines (± 6° from horizontal), V and U;
- ``cheek``: an isotropic texture: band-limited Gaussian noise plus a network of shallow V furrows at random
  orientations (the polygonal furrow pattern of cheek skin).

Groove depths 50–400 µm, widths 0.2–1.5 mm; each groove's wall slope is at most ~0.55 (29°), so with light
slants ≤ 50° no point faces away from a light and no wall casts a shadow (the check renders stay inside the
regime where Lambertian PS is exact).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import ndimage

FAMILIES = ("cross", "forehead", "cheek")
#: Default pixel side (mm) and view size (px): a 10.24 mm patch.
PIXEL_SIZE_MM = 0.08
VIEW_PX = 128


@dataclass(frozen=True)
class Groove:
    """One straight (optionally wavy) groove: a V or raised-cosine U cross-section along a line.

    ``angle_deg`` is the direction of the line from the +x axis; ``offset_mm`` its signed distance from the
    patch centre along the line's normal; the centreline is displaced by ``wave_mm · sin(2π s / wavelength)``
    along that normal (s the distance along the line).
    """

    profile: str  # "V" or "U"
    depth_mm: float
    width_mm: float
    angle_deg: float
    offset_mm: float
    wave_mm: float = 0.0
    wavelength_mm: float = 6.0

    def distance(self, x, y):
        """Signed distance (mm) across the groove of the points (x, y)."""
        a = np.deg2rad(self.angle_deg)
        s = x * np.cos(a) + y * np.sin(a)
        u = -x * np.sin(a) + y * np.cos(a) - self.offset_mm
        return u - self.wave_mm * np.sin(2 * np.pi * s / self.wavelength_mm)

    def height(self, x, y):
        """Height (mm, ≤ 0) of the groove alone."""
        t = np.clip(np.abs(self.distance(x, y)) / (0.5 * self.width_mm), 0.0, 1.0)
        if self.profile == "V":
            return -self.depth_mm * (1.0 - t)
        return -self.depth_mm * 0.5 * (1.0 + np.cos(np.pi * t))

    def core(self, x, y):
        """Where the groove is deeper than half its depth (its full width at half maximum)."""
        return np.abs(self.distance(x, y)) < 0.25 * self.width_mm


@dataclass(frozen=True)
class HeightField:
    """A rendered surface: heights on the vertex grid and everything the truth needs.

    Attributes
    ----------
    z_mm : (Hv, Wv) float64
        Vertex heights, row 0 at the top; ``Hv = subdiv · (H + 2 margin_px) + 1``.
    pixel_size_mm, view_px, margin_px, subdiv
        Grid geometry (the view is ``view_px × view_px`` pixels).
    labels : (Hv, Wv) int16
        Groove index + 1 at vertices in a groove's core (the deepest groove wins), 0 elsewhere.
    family, seed, grooves, texture_rms_mm
        What was built (for ``meta``).
    """

    z_mm: np.ndarray
    pixel_size_mm: float
    view_px: int
    margin_px: int
    subdiv: int
    labels: np.ndarray
    family: str
    seed: int
    grooves: tuple[Groove, ...] = ()
    texture_rms_mm: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def step_mm(self) -> float:
        return self.pixel_size_mm / self.subdiv

    def vertex_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """x (right) and y (up) of every vertex, mm, the view centred on the origin."""
        n = self.z_mm.shape[0]
        half = 0.5 * (n - 1) * self.step_mm
        c = np.linspace(-half, half, n)
        return np.meshgrid(c, -c)  # row 0 = largest y

    def vertices(self) -> np.ndarray:
        """(Hv·Wv, 3) float64 vertex positions (x, y, z) in mm, row-major."""
        x, y = self.vertex_xy()
        return np.stack([x.ravel(), y.ravel(), self.z_mm.ravel()], axis=1)

    def faces(self) -> np.ndarray:
        """(2·(Hv−1)·(Wv−1), 3) uint32 triangles, counter-clockwise seen from +z (normals up)."""
        n = self.z_mm.shape[0]
        idx = np.arange(n * n).reshape(n, n)
        a, b = idx[:-1, :-1], idx[:-1, 1:]  # top-left, top-right
        d, c = idx[1:, :-1], idx[1:, 1:]  # bottom-left, bottom-right
        # row index grows downward (−y): (a, d, c) and (a, c, b) are counter-clockwise in x-y
        tris = np.stack([np.stack([a, d, c], -1), np.stack([a, c, b], -1)], axis=2)  # (n-1, n-1, 2, 3)
        return tris.reshape(-1, 3).astype(np.uint32)

    def face_normals(self) -> np.ndarray:
        """(n−1, n−1, 2, 3) unit normals of the triangles, from their exact vertices."""
        v = self.vertices().reshape(*self.z_mm.shape, 3)
        a, b, d, c = v[:-1, :-1], v[:-1, 1:], v[1:, :-1], v[1:, 1:]
        n1 = np.cross(d - a, c - a)
        n2 = np.cross(c - a, b - a)
        nn = np.stack([n1, n2], axis=2)
        return nn / np.linalg.norm(nn, axis=-1, keepdims=True)

    def _view(self, a: np.ndarray, per_vertex: bool) -> np.ndarray:
        m = self.margin_px * self.subdiv
        n = self.view_px * self.subdiv
        return a[m:m + n + (1 if per_vertex else 0), m:m + n + (1 if per_vertex else 0)]

    def truth(self) -> dict:
        """The truth of the view: ``height_mm`` (H, W), ``normals`` (H, W, 3), ``wrinkle_labels`` (H, W)."""
        s, h = self.subdiv, self.view_px
        centre = slice(s // 2, s * h, s)
        z = self._view(self.z_mm, True)[centre, centre]
        lab = self._view(self.labels, True)[centre, centre]
        fn = self._view(self.face_normals(), False)  # (s h, s h, 2, 3)
        nm = fn.reshape(h, s, h, s, 2, 3).mean(axis=(1, 3, 4))
        nm /= np.linalg.norm(nm, axis=-1, keepdims=True)
        return {"height_mm": z.astype(np.float32), "normals": nm.astype(np.float32),
                "wrinkle_labels": lab.astype(np.uint8)}

    def describe(self) -> dict:
        """JSON-ready description for the scene's ``meta``."""
        return {"family": self.family, "geometry_seed": self.seed, "pixel_size_mm": self.pixel_size_mm,
                "view_px": self.view_px, "margin_px": self.margin_px, "subdiv": self.subdiv,
                "texture_rms_mm": self.texture_rms_mm, "grooves": [asdict(g) for g in self.grooves],
                "groove_depths_mm": [g.depth_mm for g in self.grooves],
                "groove_widths_mm": [g.width_mm for g in self.grooves], **self.extra}


def _width(profile: str, depth: float, slope: float) -> float:
    """Width giving a V groove the wall slope ``slope`` (U: its steepest slope), clipped to 0.2–1.5 mm."""
    w = (2.0 if profile == "V" else np.pi) * depth / slope
    return float(np.clip(w, 0.2, 1.5))


def _texture(rng, shape, step_mm: float, rms_mm: float, corr_mm: float) -> np.ndarray:
    """Isotropic band-limited Gaussian noise (Gaussian-filtered white noise) of RMS ``rms_mm``."""
    if rms_mm <= 0:
        return np.zeros(shape)
    t = ndimage.gaussian_filter(rng.standard_normal(shape), corr_mm / step_mm, mode="wrap")
    return rms_mm * (t - t.mean()) / t.std()


def _grooves(family: str, rng) -> list[Groove]:
    if family == "cross":
        a0 = rng.uniform(-30, 30)
        a1 = a0 + rng.uniform(50, 90)
        depths_v = rng.choice([0.05, 0.1, 0.2, 0.3, 0.4], 2, replace=False)
        depths_u = rng.choice([0.05, 0.1, 0.15, 0.25], 2, replace=False)
        out = []
        for i, d in enumerate(depths_v):
            out.append(Groove("V", float(d), _width("V", d, rng.uniform(0.45, 0.55)), float(a0),
                              (-1.7 + 3.4 * i) + rng.uniform(-0.3, 0.3)))
        for i, d in enumerate(depths_u):
            out.append(Groove("U", float(d), _width("U", d, rng.uniform(0.4, 0.55)), float(a1),
                              (-1.9 + 3.8 * i) + rng.uniform(-0.3, 0.3)))
        return out
    if family == "forehead":
        n = int(rng.integers(4, 6))
        spacing = 8.0 / n
        out = []
        for i in range(n):
            p = "V" if rng.random() < 0.5 else "U"
            d = float(rng.uniform(0.05, 0.4))
            out.append(Groove(p, d, _width(p, d, rng.uniform(0.4, 0.55)), float(rng.uniform(-6, 6)),
                              -4.0 + spacing * (i + 0.5) + rng.uniform(-0.2, 0.2),
                              wave_mm=float(rng.uniform(0.05, 0.2)), wavelength_mm=float(rng.uniform(5, 9))))
        return out
    if family == "cheek":
        out = []
        for _ in range(10):
            d = float(rng.uniform(0.05, 0.12))
            out.append(Groove("V", d, _width("V", d, rng.uniform(0.4, 0.55)), float(rng.uniform(0, 180)),
                              float(rng.uniform(-6.5, 6.5))))
        return out
    raise ValueError(f"unknown family {family!r}; valid are {FAMILIES}")


def make_heightfield(family: str, seed: int, *, pixel_size_mm: float = PIXEL_SIZE_MM, view_px: int = VIEW_PX,
                     margin_px: int = 16, subdiv: int = 2) -> HeightField:
    """The height field of ``family`` for ``seed`` (same seed, same surface).

    Parameters
    ----------
    family : one of :data:`FAMILIES`
    seed : int
    pixel_size_mm, view_px : the view: ``view_px²`` pixels of ``pixel_size_mm``
    margin_px : surface beyond the view on each side (pixels); subsurface scenes need several mm
    subdiv : even number of mesh cells per pixel side
    """
    if subdiv % 2:
        raise ValueError("subdiv must be even (pixel centres must be vertices)")
    rng = np.random.default_rng([FAMILIES.index(family), seed])
    grooves = _grooves(family, rng)
    n = subdiv * (view_px + 2 * margin_px) + 1
    step = pixel_size_mm / subdiv
    hf = HeightField(np.zeros((n, n)), pixel_size_mm, view_px, margin_px, subdiv, np.zeros((n, n), np.int16),
                     family, seed)
    x, y = hf.vertex_xy()
    rms = {"cross": 0.004, "forehead": 0.004, "cheek": 0.012}[family]
    z = _texture(rng, (n, n), step, rms, 0.15)
    g = np.stack([gr.height(x, y) for gr in grooves])  # (G, n, n)
    deepest = np.argmin(g, axis=0)
    z = z + g.min(axis=0)  # overlapping grooves: the deeper one (no stacking at crossings)
    core = np.stack([gr.core(x, y) for gr in grooves])
    labels = np.where(np.take_along_axis(core, deepest[None], 0)[0], deepest + 1, 0).astype(np.int16)
    return HeightField(z, pixel_size_mm, view_px, margin_px, subdiv, labels, family, seed, tuple(grooves), rms)
