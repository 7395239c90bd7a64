"""Planner and labels on a moderately sized labels-only run of the default preset: planned events are
labelled to the frame, presence matches the config, attributes match what was rendered."""

import numpy as np
import pytest

from uavfuse.data.synth.config import SynthConfig, as_synth_config
from uavfuse.data.synth.labels import REASON_OC, REASON_OV, ModalityLabels, measure_attributes
from uavfuse.data.synth.sequence import generate_sequence
from uavfuse.data.synth.trajectory import speed_limits

N_SEQUENCES = 120
MODALITIES = ("infrared", "visible")


@pytest.fixture(scope="module")
def run():
    cfg = SynthConfig()
    return cfg, [generate_sequence(cfg, "train", i, render=False) for i in range(N_SEQUENCES)]


def planned_absence(seq, modality: str) -> np.ndarray:
    mask = np.zeros(seq.plan.n_frames, dtype=bool)
    for e in seq.plan.traj.events:
        if e.kind == "oc" or (e.kind == "ov" and e.modality == modality):
            mask[e.start : e.stop] = True
    return mask


def test_planned_absences_are_labelled_to_the_frame(run):
    _, seqs = run
    realised = {"ov": 0, "oc": 0}
    for seq in seqs:
        for modality in MODALITIES:
            np.testing.assert_array_equal(
                ~seq.labels[modality].exist, planned_absence(seq, modality), seq.name
            )
        for e in seq.plan.traj.events:
            realised[e.kind] = realised.get(e.kind, 0) + 1
        if seq.plan.request.absence is not None:  # every requested absence event was realised
            assert any(e.kind == seq.plan.request.absence for e in seq.plan.traj.events), seq.name
    assert realised["ov"] > 20 and realised["oc"] > 8


def test_presence_fractions_match_config(run):
    cfg, seqs = run
    frames = sum(s.plan.n_frames for s in seqs)
    vis = np.concatenate([s.labels["visible"].exist for s in seqs])
    ir = np.concatenate([s.labels["infrared"].exist for s in seqs])
    assert vis.size == ir.size == frames
    assert vis.mean() == pytest.approx(cfg.presence.visible, abs=0.025)
    assert ir.mean() == pytest.approx(cfg.presence.infrared, abs=0.006)
    # most visible absences are out of the visible view while the thermal camera still sees the target
    assert (ir & ~vis).mean() == pytest.approx((1 - cfg.presence.visible) - 0.75 * 0.01, abs=0.025)
    assert (vis & ~ir).mean() < 0.01


def test_boxes_inside_image_and_absent_frames_written_empty_or_zero(run):
    cfg, seqs = run
    absent_rects = []
    for seq in seqs:
        for modality in MODALITIES:
            lab = seq.labels[modality]
            w_img, h_img = lab.frame_size
            box = lab.boxes[lab.exist]
            assert np.isnan(lab.boxes[~lab.exist]).all()
            assert (box[:, :2] >= 0).all() and (box[:, 2:] >= 1).all()
            assert (box[:, 0] + box[:, 2] <= w_img).all() and (box[:, 1] + box[:, 3] <= h_img).all()
            assert (box == np.round(box)).all()
            for t, rect in enumerate(lab.gt_rect):
                if lab.exist[t]:
                    assert rect == [int(v) for v in lab.boxes[t]] and all(type(v) is int for v in rect)
                else:
                    assert rect in ([], [0, 0, 0, 0])
                    absent_rects.append(rect == [0, 0, 0, 0])
            json_doc = lab.to_json()
            assert set(json_doc) == {"exist", "gt_rect"} and set(json_doc["exist"]) <= {0, 1}
    assert np.mean(absent_rects) == pytest.approx(cfg.presence.zero_rect_share, abs=0.07)


def test_absence_reasons_follow_the_geometry(run):
    """Out-of-view frames have the sprite centre outside that image, occluded frames inside it; the
    sidecar's OV / OC flags say whether the sequence has such a frame in some modality."""
    _, seqs = run
    for seq in seqs:
        ov = oc = False
        for modality in MODALITIES:
            lab = seq.labels[modality]
            w_img, h_img = lab.frame_size
            inside = (lab.center[:, 0] >= 0) & (lab.center[:, 0] <= w_img)
            inside &= (lab.center[:, 1] >= 0) & (lab.center[:, 1] <= h_img)
            assert (~inside[lab.reason == REASON_OV]).all()
            assert inside[lab.reason == REASON_OC].all()
            assert ((lab.reason == 0) == lab.exist).all()
            ov |= bool((~lab.exist & ~inside).any())
            oc |= bool((~lab.exist & inside).any())
        assert seq.attributes["OV"] == ov and seq.attributes["OC"] == oc, seq.name


def test_fm_and_sv_flags_match_the_rendered_motion(run):
    cfg, seqs = run
    a = cfg.attributes
    for seq in seqs:
        fm = sv = False
        for modality in MODALITIES:
            lab = seq.labels[modality]
            diag = np.hypot(*lab.frame_size)
            step = np.hypot(*np.diff(lab.center, axis=0).T) / diag
            fm |= bool((step[lab.exist[1:] & lab.exist[:-1]] >= a.fm_speed).any())
            spans = lab.span[lab.exist]
            sv |= bool(spans.max() / spans.min() >= a.sv_ratio)
        assert seq.attributes["FM"] == fm and seq.attributes["SV"] == sv, seq.name
        # and they are what was planned: bursts make FM, an approach/recede ramp makes SV
        assert fm == any(e.kind == "fm" for e in seq.plan.traj.events), seq.name
        assert sv == seq.plan.conditions.sv, seq.name


def test_speed_cap_outside_bursts_and_burst_speed(run):
    cfg, seqs = run
    for seq in seqs:
        cams, traj = seq.plan.cams, seq.plan.traj
        cap, fm_unit = speed_limits(cfg, cams)
        step = np.hypot(*np.diff(traj.center, axis=0).T)  # world units per frame
        in_burst = np.zeros(step.size, dtype=bool)
        for e in traj.events:
            if e.kind == "fm":
                in_burst[e.start : e.stop] = True
                assert step[e.start : e.stop].mean() >= 1.5 * fm_unit * (1 - 1e-9)
        assert (step[~in_burst] <= 3 * cap * (1 + 1e-9)).all(), seq.name
        for cam in cams.values():  # below the FM threshold in every camera
            assert (step[~in_burst] * cam.f / cam.diag < cfg.attributes.fm_speed).all()


def test_path_stays_between_consecutive_waypoints(run):
    _, seqs = run
    for seq in seqs[:30]:
        traj = seq.plan.traj
        frames = traj.waypoint_frames
        for a, b in zip(frames[:-1], frames[1:], strict=True):
            seg = traj.center[a : b + 1]
            lo = np.minimum(seg[0], seg[-1]) - 1e-12
            hi = np.maximum(seg[0], seg[-1]) + 1e-12
            assert ((seg >= lo) & (seg <= hi)).all()


def test_size_ratio_of_sv_and_other_sequences(run):
    cfg, seqs = run
    r = cfg.attributes.sv_ratio
    for seq in seqs:
        ratio = seq.plan.traj.span.max() / seq.plan.traj.span.min()
        if seq.plan.conditions.sv:
            assert ratio >= r ** cfg.motion.sv_span[0] * (1 - 1e-9)
        else:
            assert ratio <= r**cfg.motion.scale_wobble * (1 + 1e-9)


def test_labels_only_path_equals_rendered_path():
    cfg = as_synth_config(
        {"n_frames": [14, 14], "visible": {"width": 128, "height": 72}, "attributes": {"fm_speed": 0.05}}
    )
    for index in range(3):
        fast = generate_sequence(cfg, "val", index, render=False)
        full = generate_sequence(cfg, "val", index, render=True)
        assert fast.attributes == full.attributes
        for modality in MODALITIES:
            a, b = fast.labels[modality], full.labels[modality]
            np.testing.assert_array_equal(a.exist, b.exist)
            np.testing.assert_array_equal(a.boxes, b.boxes)
            assert a.gt_rect == b.gt_rect
            assert full.frames[modality].shape == (14, a.frame_size[1], a.frame_size[0], 3)


def _labels(centers, spans, exist, reason=None, size=(100, 100)) -> ModalityLabels:
    n = len(exist)
    exist = np.asarray(exist, dtype=bool)
    reason = np.zeros(n, dtype=np.int8) if reason is None else np.asarray(reason, dtype=np.int8)
    return ModalityLabels(
        exist,
        np.zeros((n, 4)),
        [],
        reason,
        np.asarray(centers, float),
        np.asarray(spans, float),
        np.ones(n),
        size,
    )


def test_measure_attributes_thresholds_by_hand():
    cfg = SynthConfig()
    cfg.attributes.fm_speed, cfg.attributes.sv_ratio = 0.03, 2.0
    diag = np.hypot(100, 100)
    # a step just over 0.03 diagonal between present frames -> FM; spans 5 .. 10 -> SV (ratio 2)
    fast = _labels([[0, 0], [0.0301 * diag, 0], [0.05 * diag, 0]], [5, 7, 10], [1, 1, 1])
    slow = _labels([[0, 0], [0.0299 * diag, 0], [0, 0]], [5, 5, 9.99], [1, 1, 1])
    # a fast step next to an absent frame does not count
    gap = _labels([[0, 0], [50, 0], [50, 1]], [5, 5, 5], [1, 0, 1], reason=[0, REASON_OC, 0])
    row = measure_attributes(cfg, {"visible": fast, "infrared": slow}, "mid", li=True, lr=False)
    assert row == {
        "TC": True,
        "FM": True,
        "SV": True,
        "LI": True,
        "LR": False,
        "OV": False,
        "OC": False,
        "TC_tier": "mid",
    }
    row = measure_attributes(cfg, {"visible": slow, "infrared": gap}, None, li=False, lr=True)
    assert row == {
        "TC": False,
        "FM": False,
        "SV": False,
        "LI": False,
        "LR": True,
        "OV": False,
        "OC": True,
        "TC_tier": None,
    }
    ov = _labels([[0, 0], [0, 0]], [5, 5], [1, 0], reason=[0, REASON_OV])
    assert measure_attributes(cfg, {"visible": ov}, None, False, False)["OV"]
