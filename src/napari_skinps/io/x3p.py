"""Height maps as ISO 25178-72 X3P files, written and read back (Qt-free); meshes are in :mod:`.meshes`.

Public objects
--------------
write_x3p        a (H, W) height map (mm) as an X3P container, atomically.
read_x3p         read an X3P file back: ``(height_mm, pixel_size_mm, metadata)``, checksums verified.
ExportError      raised for bad input and for damaged / unsupported files (a ``ValueError``; from
                 :mod:`.native`, shared by every writer).

The X3P container
-----------------
X3P is the file format of ISO 25178-72:2017 ("XML file format x3p"), which took over ISO 5436-2:2012's format
and the openGPS reference implementation (https://sourceforge.net/projects/open-gps/, schema namespace
``http://www.opengps.eu/2008/ISO5436_2``). The file is a zip archive holding:

``main.xml``
    Root ``p:ISO5436_2`` with four records:

    * Record1: ``Revision`` "ISO5436 - 2000", ``FeatureType`` ``SUR`` (areal surface), ``Axes``: ``CX`` and
      ``CY`` of ``AxisType`` ``I`` (incremental) with ``DataType`` ``D``, ``Increment`` = pixel size **in metres**
      and ``Offset`` 0; ``CZ`` of ``AxisType`` ``A`` (absolute) with ``DataType`` ``D`` (float64, default) or
      ``F`` (float32), ``Increment`` 1 and ``Offset`` 0, so the stored values are heights **in metres**.
    * Record2: ``Date`` (xsd:dateTime), ``Creator``, ``Instrument`` (Manufacturer, Model, Serial, Version),
      ``CalibrationDate``, ``ProbingSystem`` (Type ``NonContacting``, Identification) and ``Comment``. The
      ``Comment`` holds the caller's ``metadata`` dict as JSON (prefixed ``napari-skinps metadata:``) so that it
      round-trips; keys ``creator``, ``manufacturer``, ``model``, ``serial``, ``version``, ``date``,
      ``calibration_date`` and ``probing_id`` additionally fill the matching Record2 fields.
    * Record3: ``MatrixDimension`` (SizeX = W columns, SizeY = H rows, SizeZ = 1) and a ``DataLink`` with
      ``PointDataLink`` ``bindata/data.bin`` and ``MD5ChecksumPointData`` (hex MD5 of data.bin).
    * Record4: ``ChecksumFile`` ``md5checksum.hex``.

``bindata/data.bin``
    The heights as little-endian float64 (or float32), x index fastest then y: i.e. the (H, W) array in C order,
    row index = Y index, column index = X index. No flip is applied, so viewers (MountainsMap, Gwyddion,
    surfalize) show the map the way napari does; the project's y-up frame is ``y = -row * px`` (see
    :func:`~.meshes.height_to_mesh`), the X3P's Y axis runs along increasing rows.
``md5checksum.hex``
    ``"<md5 of main.xml> *main.xml"`` (md5sum's binary-mode line).

Invalid points: with float data the X3P convention is an IEEE NaN in the point data; no ``validpoints`` file is
written (the standard needs that bit array only for integer data). ``mask`` (True = valid) sets the invalid
points to NaN. :func:`read_x3p` also reads integer (``I``/``L``) data with the CZ increment/offset and an
optional ``ValidPointsLink`` bit array (1 = valid, first point in the lowest bit), but those paths are only
tested on our own files.

References
----------
.. [1] ISO 25178-72:2017, Geometrical product specifications (GPS) - Surface texture: Areal - Part 72: XML
       file format x3p.
.. [2] ISO 5436-2:2012, Softgauges (the origin of the format), and the openGPS X3P library / ISO5436_2.xsd.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError
from .imagefile import check_memory
from .jsonio import json_text
from .native import ExportError, atomic_write

__all__ = ["ExportError", "X3P_NAMESPACE", "read_x3p", "write_x3p"]

X3P_NAMESPACE = "http://www.opengps.eu/2008/ISO5436_2"
_XSI = "http://www.w3.org/2001/XMLSchema-instance"
_SCHEMA_LOCATION = f"{X3P_NAMESPACE} {X3P_NAMESPACE}/ISO5436_2.xsd"
_DATA_NAME = "bindata/data.bin"
_CHECKSUM_NAME = "md5checksum.hex"
_COMMENT_PREFIX = "napari-skinps metadata: "
_X3P_DTYPES = {"D": "<f8", "F": "<f4", "L": "<i4", "I": "<i2"}


# ---------------------------------------------------------------------------------------------- validation
def _check_height(height_mm, name: str = "height_mm") -> np.ndarray:
    h = np.asarray(height_mm)
    if h.ndim != 2:
        raise ExportError(f"{name} must be a 2-D (H, W) array, got shape {h.shape}")
    if h.shape[0] < 1 or h.shape[1] < 1:
        raise ExportError(f"{name} must not be empty, got shape {h.shape}")
    if not (np.issubdtype(h.dtype, np.floating) or np.issubdtype(h.dtype, np.integer)) or h.dtype == bool:
        raise ExportError(f"{name} must be a real numeric array, got dtype {h.dtype}")
    h = h.astype(np.float64)
    if np.isinf(h).any():
        raise ExportError(f"{name} contains ±inf; use NaN (or mask) for invalid points")
    return h


def _check_pixel_size(pixel_size_mm) -> float:
    try:
        px = float(pixel_size_mm)
    except (TypeError, ValueError):
        raise ExportError(f"pixel_size_mm must be a positive number (mm), got {pixel_size_mm!r}") from None
    if not math.isfinite(px) or px <= 0:
        raise ExportError(f"pixel_size_mm must be a positive finite number (mm), got {pixel_size_mm!r}")
    return px


def _apply_mask(h: np.ndarray, mask) -> np.ndarray:
    if mask is None:
        return h
    m = np.asarray(mask)
    if m.shape != h.shape:
        raise ExportError(f"mask must have the height's shape {h.shape}, got {m.shape}")
    h = h.copy()
    h[~m.astype(bool)] = np.nan
    return h


# ---------------------------------------------------------------------------------------------- X3P
def _md5(data: bytes) -> str:
    return hashlib.md5(data).hexdigest()


def _sub(parent: ET.Element, tag: str, text=None) -> ET.Element:
    el = ET.SubElement(parent, tag)
    if text is not None:
        el.text = str(text)
    return el


def _fmt_float(x: float) -> str:
    return repr(float(x))  # shortest string that round-trips a float64 exactly


def _iso_date(value) -> str:
    if value is None:
        return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")
    if isinstance(value, _dt.datetime):
        if value.tzinfo is None:
            value = value.astimezone()
        return value.isoformat(timespec="seconds")
    if isinstance(value, _dt.date):
        return _dt.datetime(value.year, value.month, value.day).astimezone().isoformat(timespec="seconds")
    try:
        parsed = _dt.datetime.fromisoformat(str(value))
    except ValueError:
        raise ExportError(f"metadata date must be an ISO 8601 date/time, got {value!r}") from None
    return _iso_date(parsed)


def _package_version() -> str:
    try:
        from .. import __version__
    except ImportError:  # pragma: no cover
        return "unknown"
    return str(__version__)


def _main_xml(shape, px_m: float, data_type: str, data_md5: str, metadata: dict) -> bytes:
    ET.register_namespace("p", X3P_NAMESPACE)
    ET.register_namespace("xsi", _XSI)
    root = ET.Element(f"{{{X3P_NAMESPACE}}}ISO5436_2", {f"{{{_XSI}}}schemaLocation": _SCHEMA_LOCATION})

    r1 = _sub(root, "Record1")
    _sub(r1, "Revision", "ISO5436 - 2000")
    _sub(r1, "FeatureType", "SUR")
    axes = _sub(r1, "Axes")
    for name in ("CX", "CY"):
        ax = _sub(axes, name)
        _sub(ax, "AxisType", "I")
        _sub(ax, "DataType", "D")
        _sub(ax, "Increment", _fmt_float(px_m))
        _sub(ax, "Offset", "0")
    cz = _sub(axes, "CZ")
    _sub(cz, "AxisType", "A")
    _sub(cz, "DataType", data_type)
    _sub(cz, "Increment", "1")
    _sub(cz, "Offset", "0")

    date = _iso_date(metadata.get("date"))
    r2 = _sub(root, "Record2")
    _sub(r2, "Date", date)
    _sub(r2, "Creator", metadata.get("creator", "napari-skinps"))
    inst = _sub(r2, "Instrument")
    _sub(inst, "Manufacturer", metadata.get("manufacturer", "napari-skinps"))
    _sub(inst, "Model", metadata.get("model", "multispectral photometric stereo"))
    _sub(inst, "Serial", metadata.get("serial", "unknown"))
    _sub(inst, "Version", metadata.get("version", _package_version()))
    _sub(r2, "CalibrationDate", _iso_date(metadata.get("calibration_date", date)))
    probe = _sub(r2, "ProbingSystem")
    _sub(probe, "Type", "NonContacting")
    _sub(probe, "Identification", metadata.get("probing_id", "photometric stereo"))
    try:  # strict JSON (no NaN tokens); dates as ISO text like Record2's
        comment = json_text({k: v.isoformat() if isinstance(v, _dt.date) else v for k, v in metadata.items()},
                            indent=None, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ExportError(f"metadata must be JSON-serialisable ({exc})") from None
    _sub(r2, "Comment", _COMMENT_PREFIX + comment)

    r3 = _sub(root, "Record3")
    dim = _sub(r3, "MatrixDimension")
    _sub(dim, "SizeX", shape[1])
    _sub(dim, "SizeY", shape[0])
    _sub(dim, "SizeZ", 1)
    link = _sub(r3, "DataLink")
    _sub(link, "PointDataLink", _DATA_NAME)
    _sub(link, "MD5ChecksumPointData", data_md5)

    r4 = _sub(root, "Record4")
    _sub(r4, "ChecksumFile", _CHECKSUM_NAME)

    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def write_x3p(path: str | os.PathLike, height_mm, *, pixel_size_mm: float, mask=None, metadata: dict | None = None,
              overwrite: bool = False, data_type: str = "D") -> Path:
    """Write a (H, W) height map in mm as an ISO 25178-72 X3P file (see the module docstring), atomically.

    Parameters
    ----------
    path : path-like
        Target file (conventionally ``.x3p``). An existing file is replaced only with ``overwrite=True``.
    height_mm : (H, W) array
        Heights in mm; NaN marks invalid points. ±inf is rejected.
    pixel_size_mm : float
        Sampling interval in x and y, mm (written in metres).
    mask : (H, W) bool array, optional
        True = valid; False points are written as NaN.
    metadata : dict, optional
        JSON-serialisable; stored in Record2 (see the module docstring) and read back by :func:`read_x3p`.
    data_type : {"D", "F"}
        float64 (lossless for our float64/float32 heights) or float32.

    Returns
    -------
    Path of the written file.
    """
    h = _apply_mask(_check_height(height_mm), mask)
    px = _check_pixel_size(pixel_size_mm)
    if data_type not in ("D", "F"):
        raise ExportError(f"data_type must be 'D' (float64) or 'F' (float32), got {data_type!r}")
    if metadata is not None and not isinstance(metadata, dict):
        raise ExportError(f"metadata must be a dict or None, got {type(metadata).__name__}")
    metadata = dict(metadata or {})
    data = np.ascontiguousarray(h / 1e3, dtype=_X3P_DTYPES[data_type]).tobytes()
    xml = _main_xml(h.shape, px / 1e3, data_type, _md5(data), metadata)
    with atomic_write(path, overwrite=overwrite) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            zf.writestr("main.xml", xml)
            zf.writestr(_CHECKSUM_NAME, f"{_md5(xml)} *main.xml\n")
            zf.writestr(_DATA_NAME, data)
    return Path(path)


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _child(parent: ET.Element | None, name: str, path: Path, *, required: bool = True) -> ET.Element | None:
    if parent is not None:
        for el in parent:
            if _local(el.tag) == name:
                return el
    if required:
        where = "main.xml" if parent is None else _local(parent.tag)
        raise ExportError(f"{path}: main.xml lacks <{name}> in <{where}>")
    return None


def _text(parent, name, path, *, required=True, default=None):
    el = _child(parent, name, path, required=required)
    if el is None or el.text is None:
        if required and el is not None:
            raise ExportError(f"{path}: <{name}> is empty in main.xml")
        return default
    return el.text.strip()


def _number(parent, name, path, default=None) -> float | None:
    s = _text(parent, name, path, required=default is None, default=None)
    if s is None:
        return default
    try:
        return float(s)
    except ValueError:
        raise ExportError(f"{path}: <{name}> is not a number: {s!r}") from None


def _count(parent, name, path) -> int:
    """A whole, finite number of points (``<SizeX>`` ...); anything else is the file's error."""
    v = _number(parent, name, path)
    if not math.isfinite(v) or v != int(v):
        raise ExportError(f"{path}: <{name}> must be a whole number, got {v}")
    return int(v)


def _member(zf: zipfile.ZipFile, name: str, path: Path) -> bytes:
    try:
        return zf.read(name)
    except KeyError:
        raise ExportError(f"{path}: the X3P archive has no {name!r}") from None


def read_x3p(path: str | os.PathLike, *, verify_checksums: bool = True) -> tuple[np.ndarray, float, dict]:
    """Read an X3P surface (``FeatureType`` SUR) back.

    ``verify_checksums`` (default True) checks the MD5 of main.xml against the Record4 checksum file and the MD5
    of the point (and valid-points) data against Record3. Some third-party writers are reported to compute the
    main.xml checksum differently; pass False to read such files (the data MD5 is then not checked either).

    Returns
    -------
    height_mm : (H, W) float64
        Heights in mm (stored metres × 1000, after the CZ increment/offset); NaN where invalid. The mm → m → mm
        conversion of a float64 file is exact to 1 ulp (values ``h / 1000 * 1000`` may differ from ``h`` in the
        last bit); the metres in ``data.bin`` are exactly ``height_mm / 1000`` rounded to float64.
    pixel_size_mm : float
        The CX increment in mm. A file whose CY increment differs raises :class:`ExportError`.
    metadata : dict
        Record2 fields (``date``, ``creator``, ``manufacturer``, ``model``, ``serial``, ``version``,
        ``calibration_date``, ``probing_type``, ``probing_id``, ``comment``), updated with the JSON metadata that
        :func:`write_x3p` stored in the comment.

    Raises
    ------
    ExportError
        Not an X3P zip, missing elements, checksum mismatch of main.xml or of the point data, size mismatch,
        unsupported layout (profiles, embedded ``DataList``, non-incremental x/y axes).
    """
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no such file")
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise ExportError(f"{path}: not an X3P file (not a zip archive)") from None
    with zf:
        xml = _member(zf, "main.xml", path)
        try:
            root = ET.fromstring(xml)
        except ET.ParseError as exc:
            raise ExportError(f"{path}: main.xml is not valid XML ({exc})") from None
        if _local(root.tag) != "ISO5436_2":
            raise ExportError(f"{path}: main.xml root is <{_local(root.tag)}>, expected <ISO5436_2>")

        r4 = _child(root, "Record4", path, required=False)
        checksum_name = _text(r4, "ChecksumFile", path, required=False, default=None) if r4 is not None else None
        if checksum_name and verify_checksums:
            line = _member(zf, checksum_name, path).decode("ascii", "replace").split()
            expected = line[0].lower() if line else ""
            if expected != _md5(xml):
                raise ExportError(f"{path}: MD5 checksum mismatch for main.xml ({checksum_name} says {expected!r}, "
                                  f"main.xml has {_md5(xml)!r}); the file is damaged or was edited")

        r1 = _child(root, "Record1", path)
        feature = _text(r1, "FeatureType", path)
        if feature != "SUR":
            raise ExportError(f"{path}: FeatureType {feature!r} is not supported (only 'SUR' areal surfaces)")
        axes = _child(r1, "Axes", path)
        cx, cy, cz = (_child(axes, n, path) for n in ("CX", "CY", "CZ"))
        for name, ax in (("CX", cx), ("CY", cy)):
            if _text(ax, "AxisType", path) != "I":
                raise ExportError(f"{path}: axis {name} is not incremental; only gridded surfaces are supported")
        px_x = _number(cx, "Increment", path)
        px_y = _number(cy, "Increment", path, default=px_x)
        if not px_x > 0 or not math.isclose(px_x, px_y, rel_tol=1e-9):
            raise ExportError(f"{path}: CX/CY increments must be equal and positive, got {px_x} and {px_y} m")
        ztype = _text(cz, "DataType", path)
        if ztype not in _X3P_DTYPES:
            raise ExportError(f"{path}: CZ DataType {ztype!r} not supported (expected one of {list(_X3P_DTYPES)})")
        z_inc = _number(cz, "Increment", path, default=1.0)
        z_off = _number(cz, "Offset", path, default=0.0)

        r3 = _child(root, "Record3", path)
        dim = _child(r3, "MatrixDimension", path)
        nx, ny, nz = (_count(dim, n, path) for n in ("SizeX", "SizeY", "SizeZ"))
        if nz != 1:
            raise ExportError(f"{path}: SizeZ = {nz} layers is not supported (expected 1)")
        if nx < 1 or ny < 1:
            raise ExportError(f"{path}: MatrixDimension {nx}×{ny} must be positive")
        # the raw values, their float64 copy, the scaled heights and the mm result: before any is allocated
        check_memory(nx * ny * (np.dtype(_X3P_DTYPES[ztype]).itemsize + 24), f"{path}: reading {nx}×{ny} points")
        link = _child(r3, "DataLink", path, required=False)
        if link is None:
            raise ExportError(f"{path}: point data embedded in main.xml (DataList) is not supported")
        data_name = _text(link, "PointDataLink", path)
        data = _member(zf, data_name, path)
        data_md5 = _text(link, "MD5ChecksumPointData", path, required=False)
        if verify_checksums and data_md5 and data_md5.lower() != _md5(data):
            raise ExportError(f"{path}: MD5 checksum mismatch for {data_name} (main.xml says {data_md5.lower()!r}, "
                              f"data has {_md5(data)!r}); the file is damaged or was edited")
        dtype = np.dtype(_X3P_DTYPES[ztype])
        if len(data) != nx * ny * dtype.itemsize:
            raise ExportError(f"{path}: {data_name} holds {len(data)} bytes, expected {nx}×{ny}×{dtype.itemsize}")
        raw = np.frombuffer(data, dtype=dtype).reshape(ny, nx).astype(np.float64)
        z_m = raw * z_inc + z_off if (z_inc != 1.0 or z_off != 0.0) else raw

        valid_name = _text(link, "ValidPointsLink", path, required=False)
        if valid_name:
            vbytes = _member(zf, valid_name, path)
            vmd5 = _text(link, "MD5ChecksumValidPoints", path, required=False)
            if verify_checksums and vmd5 and vmd5.lower() != _md5(vbytes):
                raise ExportError(f"{path}: MD5 checksum mismatch for {valid_name}")
            bits = np.unpackbits(np.frombuffer(vbytes, np.uint8), bitorder="little")
            if bits.size < nx * ny:
                raise ExportError(f"{path}: {valid_name} holds {bits.size} bits for {nx * ny} points")
            z_m = np.where(bits[: nx * ny].reshape(ny, nx).astype(bool), z_m, np.nan)

        r2 = _child(root, "Record2", path, required=False)
        meta: dict = {}
        if r2 is not None:
            inst = _child(r2, "Instrument", path, required=False)
            probe = _child(r2, "ProbingSystem", path, required=False)
            for key, parent, tag in (("date", r2, "Date"), ("creator", r2, "Creator"),
                                     ("manufacturer", inst, "Manufacturer"), ("model", inst, "Model"),
                                     ("serial", inst, "Serial"), ("version", inst, "Version"),
                                     ("calibration_date", r2, "CalibrationDate"), ("probing_type", probe, "Type"),
                                     ("probing_id", probe, "Identification"), ("comment", r2, "Comment")):
                value = _text(parent, tag, path, required=False) if parent is not None else None
                if value is not None:
                    meta[key] = value
            comment = meta.get("comment", "")
            if comment.startswith(_COMMENT_PREFIX):
                try:
                    stored = json.loads(comment[len(_COMMENT_PREFIX):])
                except json.JSONDecodeError:
                    stored = None
                if isinstance(stored, dict):
                    del meta["comment"]
                    meta.update(stored)
    return z_m * 1e3, px_x * 1e3, meta
