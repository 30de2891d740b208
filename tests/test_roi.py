"""ROI geometry: masks counted by hand, mm <-> px, napari Shapes data, validation messages."""

import json

import numpy as np
import pytest

from napari_skinps.roi import (ROI, RoiError, parse_roi_spec, read_rois_json, rectangle, roi_mask, roi_masks,
                               rois_from_shapes)


def test_rectangle_covers_the_pixel_centres_inside_it():
    m = roi_mask(rectangle(0, 0, 9, 9), (20, 30))
    assert m.n_pixels == 100 and m.mask[:10, :10].all() and not m.clipped and m.warning == ""
    assert m.bbox == (slice(0, 10), slice(0, 10))
    m = roi_mask(rectangle(2.5, 3.2, 5.5, 7.9), (20, 30))  # centres rows 3..5, cols 4..7
    assert m.n_pixels == 3 * 4 and m.bbox == (slice(3, 6), slice(4, 8))


def test_triangle_counts_lattice_points_by_hand():
    # right triangle with legs of 49 px: centres (i, j) with i, j >= 0, i + j <= 49 -> 50 * 51 / 2
    m = roi_mask(ROI([[0, 0], [0, 49], [49, 0]], name="tri"), (60, 60))
    assert m.n_pixels == 50 * 51 // 2
    assert m.mask[0, 49] and m.mask[49, 0] and not m.mask[25, 25]


def test_mm_coordinates_are_pixel_coordinates_times_pixel_size():
    dx = 0.065
    a = rectangle(1.3, 0.65, 2.6, 3.25, pixel_size_mm=dx, name="a")
    np.testing.assert_allclose(a.vertices_px, [[20, 10], [20, 50], [40, 50], [40, 10]], atol=1e-12)
    np.testing.assert_allclose(a.vertices_mm(dx)[2], [2.6, 3.25], atol=1e-12)
    assert roi_mask(a, (64, 64)).n_pixels == 21 * 41
    assert a.area_px == pytest.approx(20 * 40)
    # 0.57 / 0.01 is 56.99999999999999 in floating point: the boundary pixel centres are still inside
    assert roi_mask(rectangle(0, 0, 0.57, 0.57, pixel_size_mm=0.01), (80, 80)).n_pixels == 58 * 58


def test_partly_outside_is_clipped_with_a_warning():
    m = roi_mask(rectangle(-10, -10, 9, 9, name="corner"), (20, 20))
    assert m.clipped and m.n_pixels == 100
    assert "corner" in m.warning and "clipped" in m.warning and "100 px" in m.warning


def test_entirely_outside_and_empty_rois_raise():
    with pytest.raises(RoiError, match=r"'far' lies entirely outside the 20×10 px map"):
        roi_mask(rectangle(30, 30, 40, 40, name="far"), (10, 20))
    with pytest.raises(RoiError, match="empty: its vertices enclose no area"):
        roi_mask(ROI([[0, 0], [5, 5], [9, 9]]), (20, 20))
    with pytest.raises(RoiError, match="no pixel centre lies inside"):
        roi_mask(rectangle(2.1, 2.1, 2.9, 2.9), (20, 20))
    with pytest.raises(RoiError, match="needs at least 4 vertices, got 2"):
        ROI([[0, 0], [1, 1]], kind="rectangle")
    with pytest.raises(RoiError, match="unknown kind 'ellipse'; valid kinds: rectangle, polygon"):
        ROI([[0, 0], [0, 1], [1, 1]], kind="ellipse")
    with pytest.raises(RoiError, match="must be finite"):
        ROI([[0, 0], [0, np.nan], [1, 1]])
    with pytest.raises(RoiError, match=r"\(N, 2\)"):
        ROI(np.zeros((4, 3)))


def test_rois_from_napari_shapes_data_divided_by_scale():
    dx = 0.05
    # what a napari Shapes layer with scale (dx, dx) holds for a rectangle over pixels 10..19 x 5..24
    data = [np.array([[10, 5], [10, 24], [19, 24], [19, 5]]) * dx, np.array([[0, 0], [0, 9], [9, 0]]) * dx]
    rois = rois_from_shapes(data, ["rectangle", "polygon"], scale=(dx, dx))
    assert [r.name for r in rois] == ["roi1", "roi2"] and rois[0].kind == "rectangle"
    assert roi_mask(rois[0], (40, 40)).n_pixels == 10 * 20
    assert roi_mask(rois[1], (40, 40)).n_pixels == 10 * 11 // 2
    with pytest.raises(RoiError, match="'ellipse'; ROIs can be: rectangle, polygon"):
        rois_from_shapes([data[0]], ["ellipse"], scale=(dx, dx))
    with pytest.raises(RoiError, match="2 shapes but shape_types has 1"):
        rois_from_shapes(data, ["rectangle"])


def test_cli_spec_and_json_files(tmp_path):
    (r,) = parse_roi_spec("rect:1,2,3,4", pixel_size_mm=0.5)
    np.testing.assert_allclose(r.vertices_px, [[2, 4], [2, 8], [6, 8], [6, 4]])
    with pytest.raises(RoiError, match="expected 'rect:r0,c0,r1,c1'"):
        parse_roi_spec("rect:1,2,3", pixel_size_mm=0.5)
    # NAME= names the rectangle (skinps polarisation's regions); row first like the unnamed form
    (named,) = parse_roi_spec("cheek=rect:1,2,3,4", pixel_size_mm=0.5)
    assert named.name == "cheek" and np.array_equal(named.vertices_px, r.vertices_px)
    assert roi_mask(named, (10, 10)).n_pixels == 5 * 5          # rows 2..6, cols 4..8
    for bad in ("=rect:1,2,3,4", "cheek=1,2,3,4"):               # no name; the x-first form is not a rectangle
        with pytest.raises(RoiError, match="name before '='|neither"):
            parse_roi_spec(bad, pixel_size_mm=0.5)
    with pytest.raises(RoiError, match="no pixel size"):
        parse_roi_spec("rect:1,2,3,4", pixel_size_mm=None)
    with pytest.raises(RoiError, match="neither"):
        parse_roi_spec(str(tmp_path / "missing.json"), pixel_size_mm=0.5)
    f = tmp_path / "rois.json"
    f.write_text(json.dumps({"rois": [{"name": "cheek", "kind": "polygon", "vertices_mm": [[0, 0], [0, 2], [2, 0]]},
                                      {"name": "px", "vertices_px": [[1, 1], [1, 5], [5, 5], [5, 1]],
                                       "kind": "rectangle"}]}))
    a, b = parse_roi_spec(str(f), pixel_size_mm=0.5)
    assert a.name == "cheek" and np.allclose(a.vertices_px, [[0, 0], [0, 4], [4, 0]])
    assert b.kind == "rectangle" and roi_mask(b, (10, 10)).n_pixels == 25
    # round trip through to_dict (what the measurement report stores)
    g = tmp_path / "again.json"
    g.write_text(json.dumps({"rois": [a.to_dict(0.5)]}))
    np.testing.assert_allclose(read_rois_json(g, pixel_size_mm=0.5)[0].vertices_px, a.vertices_px)
    f.write_text("{not json")
    with pytest.raises(RoiError, match="cannot read ROI JSON"):
        read_rois_json(f, pixel_size_mm=0.5)


def test_several_masks_by_name_with_clipping_warnings():
    rois = [rectangle(0, 0, 4, 4, name="a"), rectangle(8, 8, 20, 20, name="b")]
    masks, warnings = roi_masks(rois, (10, 10))
    assert list(masks) == ["a", "b"] and masks["a"].sum() == 25 and masks["b"].sum() == 2 * 2
    assert len(warnings) == 1 and "'b' extends beyond" in warnings[0]
    with pytest.raises(RoiError, match="names must be unique"):
        roi_masks([rois[0], rectangle(1, 1, 2, 2, name="a")], (10, 10))
