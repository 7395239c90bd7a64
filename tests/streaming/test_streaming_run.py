"""The streaming loop of ``uavfuse detect`` against the evaluation: the same frames give the same decisions,
Acc as evaluate_records computes it, constant memory however long the video, and clean failures."""

import json
import shutil
import tracemalloc
import warnings

import cv2
import numpy as np
import pytest
import torch
from detector_factory import confident_model, varied_model
from split_factory import write_tiny_split
from video_factory import SIZES, default_labels, write_frames, write_labels, write_video

from uavfuse.data import AntiUAVDataset, DatasetError, PairingWarning
from uavfuse.evaluation import evaluate_records
from uavfuse.fusion.methods import Method, StreamOutputs, apply_method
from uavfuse.records.inference import predict_split
from uavfuse.records.paired import pair_records
from uavfuse.records.schema import validate_records
from uavfuse.streaming.inputs import open_sequence, open_videos
from uavfuse.streaming.pipeline import Rule, StreamingDetector
from uavfuse.streaming.run import FRAMES_FILE, SUMMARY_FILE, VIDEO_FILE, run_detect
from uavfuse.switching.loop import DetectTrack, frame_outputs
from uavfuse.switching.switcher import Thresholds
from uavfuse.tracker.runtime import TrackedBox

HW = (64, 96)
MODALITIES = ("visible", "infrared")
STREAM_KEYS = {"box", "b_uav", "b_bg", "u", "sigma2"}
FRAME_KEYS = {"frame", "emitted", "box", "source", "b_uav", "b_bg", "u", "conflict", "sigma2", "streams"}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = write_tiny_split(tmp_path_factory.mktemp("stream") / "data")
    model = varied_model()  # opinions and σ̂² that differ from frame to frame
    dataset = AntiUAVDataset(root, "test")
    records = {
        m: validate_records(
            predict_split(
                model,
                dataset,
                m,
                img_size=HW,
                frame_stride=1,
                batch_size=1,  # the batch detect runs at: the same inputs give the same numbers
                conf_thres=0.25,
                device=torch.device("cpu"),
                progress=False,
            ),
            m,
        )
        for m in MODALITIES
    }
    return {"root": root, "model": model, "records": records, "sequence": root / "test" / "seq_d"}


def detector(model, modalities=MODALITIES, hw=HW):
    return StreamingDetector(
        {m: model for m in modalities},
        {m: hw for m in modalities},
        conf_thres=0.25,
        device=torch.device("cpu"),
    )


def read_frames(out):
    return [json.loads(line) for line in (out / FRAMES_FILE).read_text().splitlines()]


@pytest.mark.parametrize(
    ("method", "encoding", "lam"),
    [
        ("dbf", "vacuous", 1.0),
        ("dbf_doc", "objectness", 0.5),
        ("dms", "vacuous", 1.0),
        ("ir", "vacuous", 1.0),
    ],
)
def test_detect_decides_what_the_evaluation_decides_on_the_same_frames(
    setup, tmp_path, method, encoding, lam
):
    paired = pair_records(setup["records"])
    expected = apply_method(Method(method, lam, encoding), paired)
    theta = float(np.median(expected.gate_signal))  # a θ that gates some frames and reports others
    emitted = expected.emitted(theta)
    assert emitted.any() and not emitted.all()
    rule = Rule(Method(method, lam, encoding), theta)
    summary = run_detect(
        open_sequence(setup["sequence"]), detector(setup["model"]), rule, tmp_path / "out", video=False
    )
    rows = read_frames(tmp_path / "out")
    assert [r["frame"] for r in rows] == paired.frame.tolist()
    assert [r["emitted"] for r in rows] == emitted.tolist()
    sources = [expected.modalities[s] if s >= 0 else None for s in expected.source]
    assert [r["source"] for r in rows] == sources
    for row, box, b, u, ok in zip(
        rows, expected.box, expected.belief, expected.uncertainty, emitted, strict=True
    ):
        assert set(row) == FRAME_KEYS and set(row["streams"]) == set(MODALITIES)
        assert all(set(s) == STREAM_KEYS for s in row["streams"].values())
        assert (row["box"] is None) == (not ok)
        if ok:
            assert row["box"] == box.tolist()
        assert [row["b_uav"], row["b_bg"], row["u"]] == [*b, u]
    acc = evaluate_records(setup["records"], method, lam=lam, encoding=encoding, theta_cls=theta)["acc"]
    assert summary["acc"] == pytest.approx(acc, abs=1e-12)
    assert summary["frames"] == len(rows) and summary["emitted_frames"] == int(emitted.sum())
    assert json.loads((tmp_path / "out" / SUMMARY_FILE).read_text())["theta_cls"] == theta
    assert not (tmp_path / "out" / VIDEO_FILE).exists()


def test_batch_size_does_not_change_the_decisions_and_the_video_has_every_frame(setup, tmp_path):
    rule = Rule(Method("abf"), 0.5)
    source = open_sequence(setup["sequence"])
    reused = detector(setup["model"])
    one = run_detect(source, reused, rule, tmp_path / "one", batch_size=1, progress=False)
    three = run_detect(source, reused, rule, tmp_path / "three", batch_size=3, progress=False)
    a, b = read_frames(tmp_path / "one"), read_frames(tmp_path / "three")
    assert [r["emitted"] for r in a] == [r["emitted"] for r in b]
    assert one["acc"] == pytest.approx(three["acc"])
    capture = cv2.VideoCapture(str(tmp_path / "one" / VIDEO_FILE))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == one["frames"] == 8
    capture.release()
    for summary in (one, three):  # time inside the networks ≤ the wall time, in every run of one detector
        assert summary["fps"]["end_to_end"] > 0 and summary["fps"]["model"] >= summary["fps"]["end_to_end"]
        assert 0 < summary["first_batch_seconds"] < summary["seconds"]


def _pair(folder, n):
    paths = {m: write_video(folder / f"{m}.mp4", n, size) for m, size in SIZES.items()}
    return open_videos(paths)


def _peak_bytes(source, model, out):
    tracemalloc.start()
    run_detect(source, detector(model, hw=(32, 32)), Rule(Method("dbf"), 0.5), out, progress=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_memory_does_not_grow_with_the_length_of_the_video(tmp_path):
    model = confident_model()
    short, long = _pair(tmp_path / "short", 20), _pair(tmp_path / "long", 400)
    _peak_bytes(short, model, tmp_path / "warm")  # first-call allocations (caches, lazy imports)
    small = _peak_bytes(short, model, tmp_path / "a")
    large = _peak_bytes(long, model, tmp_path / "b")
    assert len(read_frames(tmp_path / "b")) == 400
    assert large - small < 512 * 1024, (small, large)  # 20× the frames, not 20× the memory


def test_videos_of_different_lengths_are_paired_over_the_shorter_with_a_warning(tmp_path):
    paths = {
        "infrared": write_video(tmp_path / "ir.mp4", 10, SIZES["infrared"]),
        "visible": write_video(tmp_path / "rgb.mp4", 12, SIZES["visible"]),
    }
    with pytest.warns(PairingWarning, match=r"ir\.mp4 has 10.*rgb\.mp4 has 12.*first 10 frames"):
        source = open_videos(paths)
    assert source.num_frames == 10 and not source.labelled
    summary = run_detect(
        source, detector(confident_model(), hw=(32, 32)), Rule(Method("dbf"), 0.5), tmp_path / "o"
    )
    assert summary["frames"] == 10 and summary["acc"] is None


def test_a_single_video_runs_one_stream(tmp_path):
    source = open_videos(
        {"infrared": write_video(tmp_path / "ir.mp4", 5, SIZES["infrared"]), "visible": None}
    )
    summary = run_detect(
        source,
        detector(confident_model(), ("infrared",), (32, 32)),
        Rule(Method("ir"), 0.5),
        tmp_path / "o",
        video=True,
    )
    rows = read_frames(tmp_path / "o")
    assert summary["frames"] == 5 and set(rows[0]["streams"]) == {"infrared"}
    assert all(r["conflict"] is None and r["source"] in ("infrared", None) for r in rows)


def test_missing_and_unreadable_videos_name_the_file(tmp_path):
    with pytest.raises(DatasetError, match=r"nothing\.mp4: video file does not exist"):
        open_videos({"visible": tmp_path / "nothing.mp4"})
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video" * 100)
    with pytest.raises(DatasetError, match=r"junk\.mp4: video cannot be opened"):
        open_videos({"infrared": junk})
    good = write_video(tmp_path / "good.mp4", 30, SIZES["visible"])
    truncated = tmp_path / "truncated.mp4"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"truncated\.mp4"):
        open_videos({"visible": truncated})


def test_a_stream_that_breaks_mid_way_leaves_no_outputs(setup, tmp_path):
    sequence = tmp_path / "seq"
    shutil.copytree(setup["sequence"], sequence)
    (sequence / "visible" / "000005.jpg").write_bytes(b"broken")
    out = tmp_path / "out"
    out.mkdir()
    (out / "earlier.txt").write_text("an earlier run")
    with pytest.raises(DatasetError, match=r"visible/000005\.jpg: frame 4 cannot be read"):
        run_detect(
            open_sequence(sequence), detector(setup["model"]), Rule(Method("dbf"), 0.5), out, progress=False
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "seq"]  # no temporary folder left
    assert sorted(p.name for p in out.iterdir()) == ["earlier.txt"]  # the earlier run is untouched


def test_a_real_layout_sequence_with_a_frames_folder_and_empty_absent_rects(tmp_path):
    folder = tmp_path / "20190925_111757_1_1"  # the release's sequence naming
    write_video(folder / "infrared.mp4", 9, SIZES["infrared"])
    write_frames(folder / "visible", 9, SIZES["visible"])  # the extracted-frames variant: 000001.jpg …
    for modality, size in SIZES.items():
        write_labels(folder / f"{modality}.json", default_labels(9, size))  # [] / [0,0,0,0] / [0] when absent
    source = open_sequence(folder)
    assert source.labelled and source.num_frames == 9 and source.name == folder.name
    assert {m: s.info.kind for m, s in source.streams.items()} == {"infrared": "mp4", "visible": "frames"}
    summary = run_detect(
        source, detector(confident_model(), hw=(32, 32)), Rule(Method("dbf"), 0.5), tmp_path / "o"
    )
    assert summary["frames"] == 9 and np.isfinite(summary["acc"])
    assert len(read_frames(tmp_path / "o")) == 9
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # equal lengths: no pairing warning
        assert open_sequence(folder).num_frames == 9


def test_a_folder_that_is_no_sequence_is_an_error(tmp_path):
    with pytest.raises(DatasetError, match="sequence folder does not exist"):
        open_sequence(tmp_path / "absent")
    with pytest.raises(DatasetError, match="not an Anti-UAV sequence folder"):
        open_sequence(tmp_path)


class _SteadyTracker:
    """Always reports the same confident box (the records' detector is what varies)."""

    def start(self, frame, box):
        self.box = np.asarray(box, dtype=np.float64)

    def step(self, frame):
        return TrackedBox(self.box, 0.9, (0.8, 0.0), 0.2, 0.05)


def test_detect_with_tracking_runs_the_detect_track_loop_and_shows_the_state(setup, tmp_path):
    paired = pair_records(setup["records"])
    streams = {m: StreamOutputs.of(paired.stream(m)) for m in MODALITIES}
    thresholds = Thresholds(cls_det=1.0, loc_det=100.0, cls_trk=0.5, loc_trk=100.0)
    loop = DetectTrack(Method("dbf"), thresholds, {m: _SteadyTracker() for m in MODALITIES})
    blank = {m: np.zeros((2, 2, 3), np.uint8) for m in MODALITIES}
    expected = [
        loop.step({m: frame_outputs(streams[m], i) for m in MODALITIES}, blank)
        for i in range(paired.num_frames)
    ]
    fresh = DetectTrack(Method("dbf"), thresholds, {m: _SteadyTracker() for m in MODALITIES})
    summary = run_detect(
        open_sequence(setup["sequence"]),
        detector(setup["model"]),
        Rule(Method("dbf"), 0.5),
        tmp_path / "o",
        tracking=fresh,
    )
    rows = read_frames(tmp_path / "o")
    assert [r["state"] for r in rows] == [o.state for o in expected]
    assert [r["emitted"] for r in rows] == [o.reported for o in expected]
    assert {o.state for o in expected} == {"DETECT", "TRACK"}  # both branches decide frames here
    assert summary["frames"] == len(rows) and np.isfinite(summary["acc"])
