"""Camera model, rig aiming, sprite rasterisation and occluder coverage against hand-computed values."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.data.synth.config import SynthConfig
from uavfuse.data.synth.geometry import Camera, Rect, sample_rig
from uavfuse.data.synth.scene import Puffs, _box_coverage, occluder_alpha
from uavfuse.data.synth.sprite import DroneShape, half_extents, rasterize
from uavfuse.data.synth.trajectory import D_PX, Occluder


def test_camera_projection_hand_values():
    cam = Camera(width=200, height=100, f=100.0, u0=0.1, v0=0.2)
    np.testing.assert_allclose(cam.to_px(np.array([0.1, 0.2])), [100.0, 50.0])
    np.testing.assert_allclose(cam.to_px(np.array([[0.2, 0.25], [0.0, 0.0]])), [[110.0, 45.0], [90.0, 70.0]])
    r = cam.rect
    assert (r.u_lo, r.u_hi, r.v_lo, r.v_hi) == pytest.approx((-0.9, 1.1, -0.3, 0.7))
    # pixel centres: column 0 covers [0, 1) -> centre 0.5
    np.testing.assert_allclose(
        cam.to_px(np.stack([cam.column_u()[:2], [0.2, 0.2]], axis=1))[:, 0], [0.5, 1.5]
    )
    np.testing.assert_allclose(cam.to_px(np.stack([[0.1, 0.1], cam.row_v()[:2]], axis=1))[:, 1], [0.5, 1.5])


def test_rect_operations():
    a, b = Rect(0, 2, 0, 1), Rect(1, 3, -1, 0.5)
    assert a.intersect(b) == Rect(1, 2, 0, 0.5)
    assert a.shrink(0.5, 0.25) == Rect(0.5, 1.5, 0.25, 0.75)
    assert Rect(0, 1, 0, 1).shrink(0.6, 0).empty
    np.testing.assert_allclose(a.clip(np.array([5.0, -3.0])), [2.0, 0.0])


def test_rig_aims_horizon_and_offsets_cameras():
    cfg = SynthConfig()
    cfg.scene.horizon = [0.9, 0.9]
    for cam_cfg in (cfg.visible, cfg.infrared):
        cam_cfg.hfov_jitter, cam_cfg.offset_jitter_deg = 0.0, 0.0
    cams = sample_rig(cfg, np.random.default_rng(0))
    vis, ir = cams["visible"], cams["infrared"]
    assert vis.to_px(np.array([0.0, 0.0]))[1] == pytest.approx(0.9 * cfg.visible.height)
    assert vis.f == pytest.approx(192 / math.tan(math.radians(13.5)))
    assert ir.f == pytest.approx(160 / math.tan(math.radians(17)))
    assert ir.u0 - vis.u0 == pytest.approx(math.tan(math.radians(0.5)))
    assert ir.v0 - vis.v0 == pytest.approx(math.tan(math.radians(1.5)))


def test_box_coverage_hand_values():
    np.testing.assert_allclose(_box_coverage(1.25, 3.5, 5), [0.0, 0.75, 1.0, 0.5, 0.0])
    np.testing.assert_allclose(_box_coverage(-math.inf, 0.5, 3), [0.5, 0.0, 0.0])


def test_tower_coverage_is_exact_area():
    cam = Camera(width=40, height=30, f=100.0, u0=0.0, v0=0.0)
    # tower from u = -0.0525 .. 0.0575 (x 14.75 .. 25.75), roof at v = 0.0225 (y = 12.75)
    occ = Occluder("tower", -0.0525, 0.0575, 0.0225)

    alpha = occluder_alpha(SimpleNamespace(occluders=(occ,), occluder_puffs=Puffs(np.zeros((0, 5)))), cam)
    assert alpha[20, 20] == 1.0 and alpha[5, 20] == 0.0 and alpha[20, 5] == 0.0
    assert alpha[12, 20] == pytest.approx(0.25)  # row 12 covers y 12..13, roof at 12.75
    assert alpha[20, 14] == pytest.approx(0.25) and alpha[20, 25] == pytest.approx(0.75)
    assert alpha.sum() == pytest.approx((25.75 - 14.75) * (30 - 12.75))


def _split(patch, line: float, axis: int) -> float:
    """Share of the sprite's coverage beyond ``line`` (px) along ``axis``, pixels apportioned by area
    (how labels weigh a pixel cut by an image border or a box-filtered occluder edge)."""
    cov = patch.coverage.astype(np.float64)
    edges = np.arange(cov.shape[1 - axis]) + (patch.x0 if axis == 0 else patch.y0)
    beyond = np.clip(edges + 1 - line, 0, 1)
    weights = beyond[None, :] if axis == 0 else beyond[:, None]
    return float((cov * weights).sum() / cov.sum())


@pytest.mark.parametrize("centre", [(20.0, 20.0), (20.5, 21.0), (31.0, 12.5)])
@pytest.mark.parametrize("span", [3.0, 9.0, 30.0, 90.0])
@pytest.mark.parametrize("yaw", [0.0, 0.4, math.pi / 4])
def test_sprite_on_grid_symmetric_centre_is_exactly_centred(centre, span, yaw):
    patch = rasterize(centre, span, yaw, DroneShape(4, 0.45), None, 0.45)
    cov = patch.coverage.astype(np.float64)
    ys, xs = np.mgrid[: cov.shape[0], : cov.shape[1]]
    assert (cov * (xs + patch.x0 + 0.5)).sum() / cov.sum() == pytest.approx(centre[0], abs=1e-6)
    assert (cov * (ys + patch.y0 + 0.5)).sum() / cov.sum() == pytest.approx(centre[1], abs=1e-6)
    assert _split(patch, centre[0], 0) == pytest.approx(0.5, abs=1e-6)
    assert _split(patch, centre[1], 1) == pytest.approx(0.5, abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    cx=st.floats(20, 21),
    cy=st.floats(20, 21),
    span=st.floats(3, 120),
    yaw=st.floats(0, 2 * math.pi),
    squash=st.floats(0.3, 0.6),
    arms=st.sampled_from([4, 6]),
)
def test_sprite_edge_crossing_is_decided_by_the_centre(cx, cy, span, yaw, squash, arms):
    """With its centre D_PX inside a straight edge at least half the sprite is inside, with the centre
    D_PX outside less than half: the rule that times planned exits and occlusions to the frame."""
    patch = rasterize((cx, cy), span, yaw, DroneShape(arms, squash), None, 0.45)
    for axis, c in ((0, cx), (1, cy)):
        assert _split(patch, c - D_PX, axis) >= 0.5
        assert _split(patch, c + D_PX, axis) < 0.5
    hu, hv = half_extents(span, squash)
    ys, xs = np.mgrid[: patch.coverage.shape[0], : patch.coverage.shape[1]]
    x, y = xs + patch.x0, ys + patch.y0
    outside = (x + 1 <= cx - hu) | (x >= cx + hu) | (y + 1 <= cy - hv) | (y >= cy + hv)
    assert patch.coverage[outside].sum() == 0.0
    assert 0.0 <= patch.coverage.min() and patch.coverage.max() <= 1.0 + 1e-6


def test_sprite_values_are_premultiplied():
    values = np.array([[10.0], [20.0], [30.0], [40.0]])
    patch = rasterize((10.3, 10.6), 16.0, 0.4, DroneShape(4, 0.5), values, 0.45)
    assert patch.value.shape == (*patch.coverage.shape, 1)
    covered = patch.coverage > 0
    ratio = patch.value[..., 0][covered] / patch.coverage[covered]
    assert ratio.min() >= 10.0 - 1e-3 and ratio.max() <= 40.0 + 1e-3
    assert (patch.value[..., 0][~covered] == 0).all()
