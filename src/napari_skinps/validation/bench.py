"""The independent physics bench: Mitsuba 3 renders of skin-like patches with exact truth (issue 13).

The renders are made by ``benchmarks/physics/render.py`` (Mitsuba 3, path tracing; not part of the package,
never run by the tests) and committed as ``tests/data/physics/<family>-<material>-<lights>L-<seed>.npz``. This
module only reads them (numpy, no Mitsuba), so methods can be scored on images made by a renderer that is not
ours. Scenes are marked ``split`` "train" (a method may choose its parameters there) or "test" (held out).

npz keys (float32 unless said): ``images`` (L, H, W, 3) float16 linear radiance, channels red, green, blue;
polarised scenes add ``images_parallel`` / ``images_crossed`` (``images`` = their sum), subsurface scenes
``images_subsurface`` (``images`` minus the glossy layer); ``lights`` (L, 3) unit
vectors surface → light, camera frame; ``height_mm`` (H, W) true height, row 0 at the top; ``normals``
(H, W, 3) true unit normals (stored float16, read as float32); ``mask`` (H, W) bool, pixels to score; ``wrinkles`` (H, W) bool, the grooves'
cores (FWHM); ``wrinkle_labels`` (H, W) uint8, groove ``i`` = ``labels == i`` (optional; else the connected
components of ``wrinkles``); ``pixel_size_mm`` scalar; ``meta`` a JSON string (family, material, per-channel
parameters with citations, groove depths and widths, light slant, spp, seeds, Mitsuba version and variant,
split).

Public objects
--------------
BenchScene        one scene: arrays, meta, ``acquisition()`` for :func:`~napari_skinps.reconstruction.reconstruct`,
                  ``score(height)`` the bench's measures of a result
BenchScore        wrinkle depth ratio and height RMS (offset and plane removed) of a height map on a scene
load_bench_scene  read one npz
bench_scenes      the scenes of a folder, filtered by family, material, polarised, split
BENCH_FOLDER      ``tests/data/physics`` of the checkout (None when it is absent, e.g. an installed package)
BenchError        a bench file is missing or malformed
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..acquisition import Acquisition, AcquisitionMetadata, GroundTruth
from ..errors import SkinpsError

__all__ = ["BENCH_FOLDER", "BenchError", "BenchScene", "BenchScore", "bench_scenes", "load_bench_scene"]

CHANNELS = ("red", "green", "blue")
_REQUIRED = ("images", "lights", "height_mm", "normals", "mask", "wrinkles", "pixel_size_mm", "meta")


def _bench_folder() -> Path | None:
    p = Path(__file__).resolve().parents[3] / "tests" / "data" / "physics"
    return p if p.is_dir() else None


BENCH_FOLDER: Path | None = _bench_folder()


class BenchError(SkinpsError, ValueError):
    """A physics-bench file is missing or malformed (the message names the file and the key)."""


@dataclass(frozen=True)
class BenchScore:
    """How close a height map comes to a bench scene's truth (:meth:`BenchScene.score`).

    Attributes
    ----------
    depth_ratio : float
        Mean over the grooves of measured / true wrinkle depth
        (:func:`~napari_skinps.validation.wrinkle_depth.compare_wrinkle_depths`; 1 exact, < 1 too shallow).
    depth_error_mm : float
        Mean absolute wrinkle-depth error, mm.
    height_rms_mm : float
        RMS height error inside the mask after removing offset and plane, mm.
    """

    depth_ratio: float
    depth_error_mm: float
    height_rms_mm: float


@dataclass(frozen=True, eq=False)
class BenchScene:
    """One rendered scene of the physics bench.

    Attributes
    ----------
    name : str
        File stem, ``<family>-<material>-<lights>L-<seed>`` (``pol-`` prefix for polarised scenes).
    images : (L, H, W, 3) float32
        Linear radiance per light, channels red, green, blue.
    lights : (L, 3) float32
        Unit vectors toward the lights, camera frame.
    height_mm : (H, W) float32
    normals : (H, W, 3) float32
    mask, wrinkles : (H, W) bool
    wrinkle_labels : (H, W) int32
        Groove ``i`` is ``wrinkle_labels == i`` (1 … N), 0 elsewhere.
    pixel_size_mm : float
    meta : dict
    components : dict
        The npz's ``images_<name>`` arrays by name, (L, H, W, 3) float32: ``parallel`` and ``crossed`` for
        polarised scenes, ``subsurface`` (the subsurface light alone, without the glossy layer) for subsurface
        scenes; empty otherwise.
    path : Path
    """

    name: str
    images: np.ndarray
    lights: np.ndarray
    height_mm: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    wrinkles: np.ndarray
    wrinkle_labels: np.ndarray
    pixel_size_mm: float
    meta: dict
    components: dict = field(default_factory=dict)
    path: Path | None = None

    @property
    def polarised(self) -> bool:
        return "crossed" in self.components

    @property
    def family(self) -> str:
        return self.meta.get("family", "")

    @property
    def material(self) -> str:
        return self.meta.get("material", "")

    @property
    def split(self) -> str:
        return self.meta.get("split", "")

    def score(self, height_mm) -> BenchScore:
        """Wrinkle depth ratio and height RMS of ``height_mm`` (H, W; mm) on this scene's mask and grooves."""
        from .metrics import height_rms
        from .wrinkle_depth import compare_wrinkle_depths

        h = np.asarray(height_mm, dtype=np.float64)
        if h.shape != self.height_mm.shape:
            raise BenchError(f"{self.name}: height is {h.shape}, the scene is {self.height_mm.shape}")
        h = np.where(self.mask, h, np.nan)  # both maps masked alike: the relief's form sees the same pixels
        c = compare_wrinkle_depths(h, np.where(self.mask, self.height_mm, np.nan), self.wrinkle_labels * self.mask,
                                   pixel_size_mm=self.pixel_size_mm)
        return BenchScore(c.ratio, c.mean_abs_error_mm, height_rms(h, self.height_mm, self.mask, remove="plane"))

    def acquisition(self, images: str = "total") -> Acquisition:
        """The scene as an :class:`~napari_skinps.acquisition.Acquisition` ready for ``reconstruct``.

        Parameters
        ----------
        images : str
            ``"total"`` (``images``) or the name of one of :attr:`components` (``"parallel"``, ``"crossed"``,
            ``"subsurface"``).
        """
        if images == "total":
            stack = self.images
        elif images in self.components:
            stack = self.components[images]
        else:
            raise BenchError(f"{self.name}: images={images!r} is not available; choose from "
                             f"{('total',) + tuple(self.components)}")
        pol = (images,) * len(self.lights) if images in ("parallel", "crossed") else None
        return Acquisition(np.ascontiguousarray(stack, dtype=np.float32), CHANNELS, self.lights,
                           pixel_size_mm=self.pixel_size_mm, polariser=pol,
                           metadata=AcquisitionMetadata(source=f"physics bench {self.name} (Mitsuba "
                                                        f"{self.meta.get('mitsuba_version', '?')})",
                                                        notes=f"split {self.split}"),
                           ground_truth=GroundTruth(normals=self.normals, height_mm=self.height_mm, mask=self.mask))


def load_bench_scene(path: str | os.PathLike) -> BenchScene:
    """Read one bench npz (:class:`BenchError` when it is missing or lacks a key)."""
    path = Path(path)
    if not path.is_file():
        raise BenchError(f"physics bench scene {path} does not exist")
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in _REQUIRED if k not in z.files]
        if missing:
            raise BenchError(f"{path.name} lacks the key(s) {missing}")
        d = {k: z[k] for k in z.files}
    images = d["images"].astype(np.float32)
    if images.ndim != 4 or images.shape[-1] != 3:
        raise BenchError(f"{path.name}: images must be (L, H, W, 3), got {images.shape}")
    wrinkles = d["wrinkles"].astype(bool)
    if "wrinkle_labels" in d:
        labels = d["wrinkle_labels"].astype(np.int32)
    else:
        from scipy import ndimage
        labels = ndimage.label(wrinkles)[0]
    comps = {k[len("images_"):]: v.astype(np.float32) for k, v in d.items() if k.startswith("images_")}
    return BenchScene(name=path.stem, images=images, lights=d["lights"].astype(np.float32),
                      height_mm=d["height_mm"].astype(np.float32), normals=d["normals"].astype(np.float32),
                      mask=d["mask"].astype(bool), wrinkles=wrinkles, wrinkle_labels=labels,
                      pixel_size_mm=float(d["pixel_size_mm"]), meta=json.loads(str(d["meta"])), components=comps,
                      path=path)


def bench_scenes(folder: str | os.PathLike | None = None, *, family: str | None = None,
                 material: str | None = None, polarised: bool | None = None,
                 split: str | None = None) -> list[BenchScene]:
    """The bench scenes of ``folder`` (default :data:`BENCH_FOLDER`) that match every filter given, by name.

    ``family``/``material``/``split`` compare with the meta's fields; ``polarised`` True keeps only polarised
    scenes, False only the others.
    """
    folder = BENCH_FOLDER if folder is None else Path(folder)
    if folder is None or not Path(folder).is_dir():
        raise BenchError(f"physics bench folder {folder} does not exist")
    out = []
    for p in sorted(Path(folder).glob("*.npz")):
        s = load_bench_scene(p)
        if ((family is None or s.family == family) and (material is None or s.material == material)
                and (split is None or s.split == split)
                and (polarised is None or s.polarised == polarised)):
            out.append(s)
    return out
