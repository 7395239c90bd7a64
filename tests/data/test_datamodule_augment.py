"""Augmentation: exact box transforms (image and boxes move together), HSV, crops, box filtering."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.data.augment import (
    AugmentParams,
    affine_matrix,
    augment_train,
    clip_and_filter,
    crop_origin,
    hflip,
    hsv_jitter,
    random_affine,
    random_crop,
    texture_map,
    transform_boxes,
)

# cv2 quantises bilinear weights to 1/32 of a source pixel; in output pixels that is <= 1.5/32 here.
EDGE_TOL = 0.06


def white_box_image(height: int, width: int, box: tuple[int, int, int, int]) -> np.ndarray:
    """Black RGB image with the pixels of the integer xyxy ``box`` white."""
    img = np.zeros((height, width, 3), dtype=np.uint8)
    x1, y1, x2, y2 = box
    img[y1:y2, x1:x2] = 255
    return img


def assert_white_matches_box(img: np.ndarray, box: np.ndarray | None, source_px: float = 1.5) -> int:
    """The white pixels of ``img`` are where the xyxy ``box`` (continuous coordinates) says.

    Bilinear sampling puts the 50 % level of an edge exactly on it, so: a pixel whose centre lies outside
    the box by more than EDGE_TOL on either axis is not white (> 127); in the rows (columns) at least half
    a source pixel (``source_px`` = its size in output pixels, an upper bound) inside the box vertically
    (horizontally), a pixel whose centre lies inside by more than EDGE_TOL horizontally (vertically) is
    white. Corners need that restriction: there the two edges' weights multiply. None = nothing white.
    Returns how many pixels were required to be white.
    """
    white = img[..., 0] > 127
    assert (img[..., 0] == img[..., 1]).all() and (img[..., 1] == img[..., 2]).all()
    if box is None:
        assert not white.any()
        return 0
    cy, cx = np.mgrid[: img.shape[0], : img.shape[1]] + 0.5
    x1, y1, x2, y2 = box
    outside = (cx < x1 - EDGE_TOL) | (cx > x2 + EDGE_TOL) | (cy < y1 - EDGE_TOL) | (cy > y2 + EDGE_TOL)
    assert not white[outside].any()
    deep = source_px / 2 + EDGE_TOL
    in_x, in_y = (cx > x1 + EDGE_TOL) & (cx < x2 - EDGE_TOL), (cy > y1 + EDGE_TOL) & (cy < y2 - EDGE_TOL)
    deep_x, deep_y = (cx > x1 + deep) & (cx < x2 - deep), (cy > y1 + deep) & (cy < y2 - deep)
    must = (in_x & deep_y) | (in_y & deep_x)
    assert white[must].all()
    return int(must.sum())


def test_transform_boxes_hand_computed():
    # s = 2 about the centre of a 10x10 image: p' = 2 (p - 5) + 5 = 2p - 5; then shift by (1, -2)
    matrix = np.array([[2.0, 0.0, -5.0 + 1.0], [0.0, 2.0, -5.0 - 2.0]])
    out = transform_boxes(np.array([[4.0, 4.0, 6.0, 6.0], [0.0, 5.0, 10.0, 7.5]]), matrix)
    np.testing.assert_allclose(out, [[4.0, 1.0, 8.0, 5.0], [-4.0, 3.0, 16.0, 8.0]])


def test_affine_matrix_ranges_and_identity():
    rng = np.random.default_rng(0)
    for _ in range(200):
        m = affine_matrix((40, 60), 0.1, 0.5, rng)
        s = m[0, 0]
        assert m[1, 1] == s and m[0, 1] == 0 and m[1, 0] == 0 and 0.5 <= s <= 1.5
        tx, ty = m[0, 2] - (30 - s * 30), m[1, 2] - (20 - s * 20)  # translation beyond the centred scale
        assert abs(tx) <= 6.0 and abs(ty) <= 4.0
    np.testing.assert_array_equal(affine_matrix((40, 60), 0.0, 0.0, rng), [[1, 0, 0], [0, 1, 0]])
    img = white_box_image(40, 60, (5, 6, 20, 30))
    out, boxes, _ = random_affine(img, np.array([[5, 6, 20, 30]]), translate=0, scale=0, rng=rng)
    np.testing.assert_array_equal(out, img)
    np.testing.assert_array_equal(boxes, [[5, 6, 20, 30]])


@pytest.mark.parametrize("seed", range(12))
def test_random_affine_moves_box_with_image(seed):
    rng = np.random.default_rng(seed)
    height, width = 48, 64
    x1, y1 = rng.integers(0, 40), rng.integers(0, 30)
    box = (int(x1), int(y1), int(x1 + rng.integers(4, 24)), int(y1 + rng.integers(4, 18)))
    img = white_box_image(height, width, box)
    out, boxes, _ = random_affine(img, np.array([box], dtype=float), translate=0.2, scale=0.5, rng=rng)
    assert out.shape == img.shape and out.dtype == np.uint8
    checked = assert_white_matches_box(out, boxes[0])
    assert checked > 0 or len(clip_and_filter(boxes, out.shape[:2])) == 0
    # the border is the YOLOv5 grey wherever the source image does not reach
    matrix_scale = (boxes[0, 2] - boxes[0, 0]) / (box[2] - box[0])
    if matrix_scale < 1:
        assert (out == 114).any()


def test_hflip_maps_boxes_and_pixels():
    img = white_box_image(20, 30, (2, 3, 9, 11))
    out, boxes = hflip(img, np.array([[2.0, 3.0, 9.0, 11.0]]))
    np.testing.assert_array_equal(boxes, [[21.0, 3.0, 28.0, 11.0]])
    np.testing.assert_array_equal(out, white_box_image(20, 30, (21, 3, 28, 11)))


def test_clip_and_filter_rules():
    boxes = np.array(
        [
            [-10.0, 0.0, 10.0, 10.0],  # half inside: kept, clipped
            [-14.0, 0.0, 6.0, 10.0],  # 30 % inside: dropped
            [5.0, 5.0, 6.5, 20.0],  # 1.5 px wide: dropped
            [130.0, 30.0, 140.0, 40.0],  # fully outside: dropped
            [3.0, 3.0, 3.0, 8.0],  # zero area: dropped
            [90.0, 40.0, 110.0, 50.0],  # exactly 50 % inside on the right edge: kept
        ]
    )
    out = clip_and_filter(boxes, (50, 100))
    np.testing.assert_array_equal(out, [[0.0, 0.0, 10.0, 10.0], [90.0, 40.0, 100.0, 50.0]])
    # the 40 % threshold is inclusive
    np.testing.assert_array_equal(clip_and_filter(np.array([[-6.0, 0, 4, 10]]), (50, 100)), [[0, 0, 4, 10]])
    assert clip_and_filter(np.zeros((0, 4)), (5, 5)).shape == (0, 4)


def test_hsv_shape_dtype_and_value_gain():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (17, 23, 3), dtype=np.uint8)
    out = hsv_jitter(img, (0.015, 0.7, 0.4), np.random.default_rng(2))
    assert out.shape == img.shape and out.dtype == np.uint8 and not np.array_equal(out, img)
    np.testing.assert_array_equal(hsv_jitter(img, (0.0, 0.0, 0.0), rng), img)
    # grey (saturation 0): hue and saturation gains do nothing, value is scaled by r_v and truncated
    grey = np.full((4, 5, 3), 100, dtype=np.uint8)
    for seed in range(5):
        r = np.random.default_rng(seed).uniform(-1, 1, 3) * (0.015, 0.7, 0.4) + 1
        out = hsv_jitter(grey, (0.015, 0.7, 0.4), np.random.default_rng(seed))
        np.testing.assert_array_equal(out, np.uint8(min(100 * r[2], 255)))


def test_crop_origin_contains_target_hand_cases():
    rng = np.random.default_rng(0)
    # target 10..20 in a 100-wide image, 32 crop: origins 0..10 contain it; all of them are reachable
    origins = {crop_origin((100, 100), (32, 32), np.array([10.0, 50, 20, 60]), rng)[1] for _ in range(400)}
    assert origins == set(range(0, 11))
    # target near the right edge: the window is pushed inside the image
    for _ in range(50):
        y0, x0 = crop_origin((40, 100), (32, 32), np.array([95.0, 30, 100, 40]), rng)
        assert x0 == 68 and y0 == 8
    # box larger than the window: the window lies inside the box
    for _ in range(50):
        _, x0 = crop_origin((40, 100), (32, 32), np.array([20.0, 0, 70, 10]), rng)
        assert 20 <= x0 <= 38


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(0, 90),
    y=st.floats(0, 70),
    w=st.floats(1, 30),
    h=st.floats(1, 30),
    seed=st.integers(0, 2**32 - 1),
)
def test_crop_contains_target_when_asked(x, y, w, h, seed):
    height, width, crop = 80, 100, 32
    box = np.array([[x, y, min(x + w, width), min(y + h, height)]])
    img = np.zeros((height, width, 3), dtype=np.uint8)
    window, shifted = random_crop(img, box, (crop, crop), target_prob=1.0, rng=np.random.default_rng(seed))
    assert window.shape == (crop, crop, 3)
    x1, y1, x2, y2 = shifted[0]
    # contained up to the sub-pixel part that an integer window cannot cover
    assert x1 >= -1 and y1 >= -1 and x2 <= crop + 1 and y2 <= crop + 1
    if box[0, 2] - box[0, 0] <= crop - 1 and box[0, 3] - box[0, 1] <= crop - 1:
        assert x1 >= 0 and y1 >= 0 and x2 <= crop and y2 <= crop


def test_crop_anywhere_and_window_content():
    rng = np.random.default_rng(3)
    box = (40, 30, 48, 36)
    img = white_box_image(80, 100, box)
    hits = 0
    for _ in range(100):
        window, shifted = random_crop(img, np.array([box], float), (24, 24), target_prob=0.0, rng=rng)
        visible = clip_and_filter(shifted, (24, 24), min_side=0.5, min_area_frac=0.0)
        assert_white_matches_box(window, visible[0] if len(visible) else None)
        hits += len(visible) > 0
    assert 0 < hits < 60  # anywhere: the 8x6 target is in some windows, but far from all


def test_crop_pads_small_image():
    img = white_box_image(10, 12, (2, 2, 6, 5))
    window, shifted = random_crop(
        img, np.array([[2.0, 2, 6, 5]]), (16, 16), target_prob=1.0, rng=np.random.default_rng(0)
    )
    assert window.shape == (16, 16, 3)
    np.testing.assert_array_equal(shifted, [[2.0, 2, 6, 5]])
    assert (window[10:] == 114).all() and (window[:, 12:] == 114).all()


@pytest.mark.parametrize("seed", range(8))
def test_augment_train_boxes_enclose_target(seed):
    params = AugmentParams(
        hsv_h=0.0, hsv_s=0.0, hsv_v=0.0, translate=0.1, scale=0.5, fliplr=0.5, train_crop=32
    )
    box = (30, 20, 44, 31)
    img = white_box_image(64, 80, box)
    out, boxes = augment_train(img, np.array([box], float), params, np.random.default_rng(seed))
    assert out.shape == (32, 32, 3) and boxes.shape[1] == 4 and len(boxes) <= 1
    if len(boxes):
        assert assert_white_matches_box(out, boxes[0]) > 0
        assert (boxes >= 0).all() and (boxes[:, [0, 2]] <= 32).all() and (boxes[:, [1, 3]] <= 32).all()
    again, boxes_again = augment_train(img, np.array([box], float), params, np.random.default_rng(seed))
    np.testing.assert_array_equal(again, out)
    np.testing.assert_array_equal(boxes_again, boxes)


def test_texture_map_is_zero_on_flat_regions_and_peaks_at_edges():
    img = np.full((40, 60, 3), 90, np.uint8)
    assert not texture_map(img).any()
    img[:, 30:] = 200  # one vertical edge at x = 30
    tex = texture_map(img)
    assert tex.shape == (40, 60) and tex.dtype == np.float32
    assert tex[20, 29] > 0 and tex[20, 5] == 0 and tex[20, 55] == 0


def test_texture_centred_crop_lands_on_the_texture_clipped_to_the_image():
    texture = np.zeros((50, 80), np.float32)
    texture[10, 70] = 1.0
    y0, x0 = crop_origin((50, 80), (16, 16), None, np.random.default_rng(0), texture)
    assert (y0, x0) == (2, 62)  # centred at (10, 70)
    texture[10, 70], texture[49, 79] = 0.0, 1.0
    assert crop_origin((50, 80), (16, 16), None, np.random.default_rng(0), texture) == (34, 64)
    assert crop_origin((50, 80), (16, 16), None, np.random.default_rng(0), texture * 0) == crop_origin(
        (50, 80), (16, 16), None, np.random.default_rng(0)
    )  # no texture: uniform, same draw as without a map


@pytest.mark.parametrize("seed", range(8))
def test_hard_negative_crops_cover_the_textured_patch_not_the_affine_border(seed):
    img = np.full((96, 160, 3), 120, np.uint8)
    img[40:48, 100:116] = 30  # a textured "building", inside the frame under any of these affine maps
    target = np.array([[10.0, 70.0, 16.0, 76.0]])
    params = AugmentParams(train_crop=32, crop_hard_prob=1.0, scale=0.5, translate=0.2, hsv_s=0, hsv_v=0)
    out, _ = augment_train(img, target, params, np.random.default_rng(seed))
    assert out.shape == (32, 32, 3)
    assert (out < 60).any()  # the dark patch is in the window (the flat frame and border alone are not)
