"""Add layer-data tuples to a viewer, replacing the data of same-named layers instead of duplicating them.

Public objects
--------------
add_or_update_layers  show ``(data, kwargs, layer_type)`` tuples; layers without ``units`` take the viewer's.
viewer_units          the viewer's world units for the last ``ndim`` axes, or None.
show_scale_bar        turn the viewer's scale bar on (it reads the layers' units: mm).
OWNER_KEY             layer metadata key of the acquisition a result layer belongs to.
"""

from __future__ import annotations

import numpy as np

__all__ = ["OWNER_KEY", "add_or_update_layers", "show_scale_bar", "viewer_units"]

#: Layer metadata key naming the acquisition (its label in the docks) a result layer belongs to.
OWNER_KEY = "skinps_owner"


def _compatible(layer, data, kwargs: dict, layer_type: str) -> bool:
    if type(layer).__name__.lower() != layer_type:
        return False
    if layer_type in ("image", "labels"):
        return (getattr(layer, "rgb", False) == bool(kwargs.get("rgb", False))
                and layer.data.ndim == data.ndim)
    return layer_type == "surface"


def _same(a, b) -> bool:
    try:
        return np.shape(a) == np.shape(b) and bool(np.allclose(a, b))
    except (TypeError, ValueError):  # not numeric (a colormap name, units)
        return a == b


def _update(layer, data, kwargs: dict, layer_type: str, restyle=()) -> None:
    if layer_type == "surface":
        layer.vertex_colors = None  # the vertex count may change with the data
        layer.data = data
        if kwargs.get("vertex_colors") is not None:
            layer.vertex_colors = kwargs["vertex_colors"]
    else:
        layer.data = data
    # only what changed: each geometry assignment makes napari recompute the extent and dims of every layer
    if "units" in kwargs and tuple(str(u) for u in layer.units) != tuple(_unit_names(kwargs["units"])):
        layer.units = kwargs["units"]
    for key in ("scale", "rotate", "translate", *(k for k in restyle if k != "contrast_limits")):
        if key in kwargs and not (key in ("scale", "rotate", "translate") and _same(getattr(layer, key),
                                                                                      kwargs[key])):
            setattr(layer, key, kwargs[key])
    if "contrast_limits" in kwargs and (not getattr(layer, "rgb", False) or "contrast_limits" in restyle):
        layer.contrast_limits_range = kwargs["contrast_limits"]
        layer.contrast_limits = kwargs["contrast_limits"]
    layer.metadata = kwargs.get("metadata", {})


def _unit_names(units) -> list[str]:
    import pint

    reg = pint.get_application_registry()
    return [str(reg.Unit(u)) if isinstance(u, str) else str(u) for u in units]


def viewer_units(viewer, ndim: int):
    """The viewer's world units for the last ``ndim`` axes (the first one repeated in front), or None."""
    units = viewer.layers.extent.units if len(viewer.layers) else None
    if not units:
        return None
    units = tuple(units)
    return units[-ndim:] if len(units) >= ndim else (units[0],) * (ndim - len(units)) + units


def show_scale_bar(viewer) -> None:
    """Show the viewer's scale bar (napari ≥ 0.9 keeps it in ``viewer.canvas.overlays``)."""
    canvas = getattr(viewer, "canvas", None)
    bar = canvas.overlays.scale_bar if canvas is not None and hasattr(canvas, "overlays") else viewer.scale_bar
    bar.visible = True


def add_or_update_layers(viewer, layer_data: list[tuple], *, owner: str | None = None, restyle=()) -> list:
    """Show ``(data, kwargs, layer_type)`` tuples in ``viewer``; returns the layers.

    A new layer gets all of ``kwargs`` (colormap, opacity, visibility, ...). A layer whose name already exists
    gets the new data, scale, rotate, translate, contrast (of a grey image) and metadata; its visibility and
    other display settings stay as the user left them, except the ``kwargs`` keys named in ``restyle`` (e.g.
    ``("contrast_limits", "gamma")`` for a layer displayed like another one; ``contrast_limits`` then applies to
    RGB too). When it cannot take the data (other layer type, RGB vs. grey, other dimensionality) it is replaced
    at the same position in the layer list.

    ``owner`` (e.g. the acquisition's label) is stored in each layer's metadata (:data:`OWNER_KEY`). A layer of
    that name that belongs to *another* owner is never replaced: the new layer is named ``"<name> [<owner>]"``
    instead, so results of several acquisitions (subjects) can be shown side by side. A same-named layer
    without an owner (made by hand or by an older version) is updated as before.

    A new layer whose ``kwargs`` name no ``units`` takes the viewer's (as napari's own "new layer" buttons do):
    napari drops all units, and the scale bar's mm, as soon as one layer's units disagree with the others'.
    """
    from napari.layers import Layer

    out = []
    for data, kwargs, layer_type in layer_data:
        name = kwargs["name"]
        if owner is not None:
            kwargs = {**kwargs, "metadata": {**kwargs.get("metadata", {}), OWNER_KEY: owner}}
            taken = viewer.layers[name] if name in viewer.layers else None
            if taken is not None and taken.metadata.get(OWNER_KEY) not in (None, owner):
                name = f"{name} [{owner}]"
                kwargs["name"] = name
        old = viewer.layers[name] if name in viewer.layers else None
        if old is not None and _compatible(old, data, kwargs, layer_type):
            _update(old, data, kwargs, layer_type, restyle)
            out.append(old)
            continue
        new = Layer.create(data, kwargs, layer_type)
        if "units" not in kwargs and (units := viewer_units(viewer, new.ndim)) is not None:
            new.units = units
        # napari 0.9 cannot add a hidden 2D RGB image while it displays 3D (its volume visual rejects the data)
        hide = viewer.dims.ndisplay == 3 and getattr(new, "rgb", False) and not new.visible
        if hide:
            new.visible = True
        if old is not None:
            index = viewer.layers.index(old)
            viewer.layers.remove(old)
            viewer.layers.insert(index, new)
        else:
            viewer.add_layer(new)
        if hide:
            new.visible = False
        out.append(new)
    return out
