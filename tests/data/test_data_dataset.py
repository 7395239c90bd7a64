"""AntiUAVDataset on tiny fixtures: listing, tracks, lazy frames, pairing, frames variant, every error."""

import pickle
import subprocess
import sys
import warnings

import cv2
import numpy as np
import pytest
from video_factory import (
    IR_SIZE,
    RGB_SIZE,
    default_labels,
    expected_boxes,
    frame_value,
    write_frames,
    write_labels,
    write_sequence,
    write_video,
)

import uavfuse.data.video as video
from uavfuse.data import AntiUAVDataset, DatasetError, PairingWarning
from uavfuse.data.video import jpeg_size


def _assert_frames(frames, indices, size):
    width, height = size
    assert len(frames) == len(indices)
    for frame, t in zip(frames, indices, strict=True):
        assert frame.dtype == np.uint8 and frame.shape == (height, width, 3)
        assert abs(float(frame[12:, 12:].mean()) - frame_value(t)) < 4  # lossy codec
        red = frame[2:6, 2:6].mean(axis=(0, 1))  # RGB order: the block is red
        assert red[0] > 200 and red[1] < 60 and red[2] < 60


def test_listing_tracks_and_lookup(tmp_path):
    labels = {name: write_sequence(tmp_path, "train", name, n=7) for name in ("seq_b", "seq_a", "seq_c")}
    (tmp_path / "train" / ".hidden").mkdir()
    (tmp_path / "train" / "list.txt").write_text("not a folder")
    ds = AntiUAVDataset(tmp_path, "train")
    assert len(ds) == 3 and [seq.name for seq in ds] == ["seq_a", "seq_b", "seq_c"]
    assert ds.names == ("seq_a", "seq_b", "seq_c")
    assert ds[1] is ds["seq_b"] and ds[np.int64(2)].name == "seq_c" and ds[-1].name == "seq_c"
    with pytest.raises(KeyError, match="nope"):
        ds["nope"]
    with pytest.raises(IndexError):
        ds[3]
    for seq in ds:
        for modality, size in (("infrared", IR_SIZE), ("visible", RGB_SIZE)):
            track = seq.track(modality)
            written = labels[seq.name][modality]
            assert track.num_frames == 7 and track.frame_size == size
            assert track.exist.dtype == bool and track.exist.tolist() == [bool(e) for e in written["exist"]]
            assert track.boxes.dtype == np.float64
            np.testing.assert_array_equal(track.boxes, expected_boxes(written))
            assert track.stream.kind == "mp4" and track.stream.fps == pytest.approx(25.0)
            assert seq.track(modality) is track  # cached
            with pytest.raises(ValueError):
                track.boxes[0, 0] = 1.0  # read-only: shared cache
        assert seq.num_frames == 7 and seq.attributes is None
    ds.validate()
    clone = pickle.loads(pickle.dumps(ds))
    np.testing.assert_array_equal(clone["seq_a"].track("visible").boxes, ds["seq_a"].track("visible").boxes)


def test_lazy_frames_with_start_stop_step(tmp_path):
    write_sequence(tmp_path, "val", "s", n=9)
    seq = AntiUAVDataset(tmp_path, "val")["s"]
    frames = seq.frames("infrared")
    assert not isinstance(frames, list) and next(frames).shape == (24, 32, 3)
    frames.close()
    _assert_frames(list(seq.frames("infrared")), range(9), IR_SIZE)
    _assert_frames(list(seq.frames("visible", step=2)), [0, 2, 4, 6, 8], RGB_SIZE)
    _assert_frames(list(seq.frames("visible", start=1, stop=8, step=3)), [1, 4, 7], RGB_SIZE)
    _assert_frames(list(seq.frames("infrared", start=5, stop=100)), [5, 6, 7, 8], IR_SIZE)
    assert list(seq.frames("infrared", start=9)) == [] and list(seq.frames("infrared", stop=0)) == []
    for bad in ({"start": -1}, {"step": 0}, {"stop": -2}):
        with pytest.raises(ValueError):
            seq.frames("infrared", **bad)
    with pytest.raises(TypeError):
        seq.frames("infrared", step=1.5)
    with pytest.raises(DatasetError, match="unknown modality 'rgb'"):
        seq.track("rgb")


class _SpyCapture:
    """Wraps a real ``cv2.VideoCapture`` and records opens and seeks; ``exact=False`` ignores seeks."""

    real = cv2.VideoCapture

    def __init__(self, path):
        self._cap = self.real(path)
        self.opens.append(path)

    def set(self, prop, value):
        self.seeks.append(int(value))
        return self._cap.set(prop, value) if self.exact else False

    def __getattr__(self, name):
        return getattr(self._cap, name)


@pytest.fixture
def spy(monkeypatch):
    """Captures are spied on and any skip of two or more frames seeks."""
    monkeypatch.setattr(_SpyCapture, "opens", [], raising=False)
    monkeypatch.setattr(_SpyCapture, "seeks", [], raising=False)
    monkeypatch.setattr(_SpyCapture, "exact", True, raising=False)
    monkeypatch.setattr(video, "SEEK_MIN_GAP", 2)
    monkeypatch.setattr(video.cv2, "VideoCapture", _SpyCapture)
    return _SpyCapture


def test_seek_path_matches_grab_path(tmp_path, spy, monkeypatch):
    write_sequence(tmp_path, "test", "s", n=12)
    seq = AntiUAVDataset(tmp_path, "test")["s"]
    monkeypatch.setattr(video, "SEEK_MIN_GAP", 10**9)
    grabbed = list(seq.frames("visible", start=2, step=4))
    assert spy.seeks == []
    monkeypatch.setattr(video, "SEEK_MIN_GAP", 2)
    spy.opens.clear()
    sought = list(seq.frames("visible", start=2, step=4))
    assert spy.seeks == [2, 6, 10] and len(spy.opens) == 1  # every seek was exact
    _assert_frames(sought, [2, 6, 10], RGB_SIZE)
    assert max(np.abs(a.astype(int) - b).max() for a, b in zip(grabbed, sought, strict=True)) <= 2


def test_inexact_seek_falls_back_to_grabbing(tmp_path, spy):
    write_sequence(tmp_path, "test", "s", n=8)
    seq = AntiUAVDataset(tmp_path, "test")["s"]
    seq.track("infrared")  # probe the header first
    spy.opens.clear()
    spy.exact = False
    _assert_frames(list(seq.frames("infrared", start=3, step=3)), [3, 6], IR_SIZE)
    assert spy.seeks == [3] and len(spy.opens) == 2  # rejected once: reopened, then grabbed forward only


def test_paired_length_with_mismatch(tmp_path):
    write_sequence(tmp_path, "train", "small_gap", n={"infrared": 21, "visible": 20})
    write_sequence(tmp_path, "train", "large_gap", n={"infrared": 6, "visible": 8})
    ds = AntiUAVDataset(tmp_path, "train")
    small = ds["small_gap"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert small.num_frames == 20  # 1 of 21 = 4.8 % apart: no warning
    assert small.track("infrared").num_frames == 21 and small.track("visible").num_frames == 20
    large = ds["large_gap"]
    with pytest.warns(PairingWarning, match=r"differ by 2 \(25.0 % of 8\)") as record:
        assert large.num_frames == 6
    assert "infrared.mp4 has 6" in str(record[0].message) and "visible.mp4 has 8" in str(record[0].message)
    assert large.track("visible").num_frames == 8  # each track keeps its own length
    assert len(list(large.frames("visible", stop=large.num_frames))) == 6
    assert len(list(large.frames("visible"))) == 8


def test_frames_variant_and_mp4_preference(tmp_path):
    written = write_sequence(tmp_path, "train", "jpg", n={"infrared": 5, "visible": 4}, form="frames")
    write_sequence(tmp_path, "train", "mixed", n=5, form={"infrared": "frames", "visible": "mp4"})
    write_sequence(tmp_path, "train", "both", n=4)
    write_frames(tmp_path / "train" / "both" / "infrared", 9, IR_SIZE)  # ignored: the mp4 wins
    (tmp_path / "train" / "jpg" / "infrared" / "Thumbs.db").write_text("ignored")
    ds = AntiUAVDataset(tmp_path, "train")
    with pytest.warns(PairingWarning, match="jpg: frame counts differ by 1"):
        ds.validate()
    seq = ds["jpg"]
    ir = seq.track("infrared")
    assert ir.stream.kind == "frames" and ir.frame_size == IR_SIZE and ir.num_frames == 5
    assert ir.stream.fps is None
    np.testing.assert_array_equal(ir.boxes, expected_boxes(written["infrared"]))
    assert seq.track("visible").frame_size == RGB_SIZE and seq.num_frames == 4
    _assert_frames(list(seq.frames("infrared", start=1, step=2)), [1, 3], IR_SIZE)
    _assert_frames(list(seq.frames("visible")), range(4), RGB_SIZE)
    mixed = ds["mixed"]
    assert mixed.track("infrared").stream.kind == "frames" and mixed.track("visible").stream.kind == "mp4"
    assert ds["both"].track("infrared").stream.kind == "mp4" and ds["both"].track("infrared").num_frames == 4


def test_jpeg_header_size_matches_decoder(tmp_path):
    for size in ((17, 5), (640, 512), (1920, 1080)):
        file = tmp_path / f"{size[0]}.jpg"
        image = np.zeros((size[1], size[0], 3), np.uint8)
        cv2.imwrite(str(file), image, [cv2.IMWRITE_JPEG_PROGRESSIVE, int(size[0] == 640)])
        assert jpeg_size(file) == size == cv2.imread(str(file)).shape[1::-1]
    head = file.read_bytes()[:40]  # SOI and part of the APP0 segment, no frame header
    for broken in (head, head[:2] + b"\x00" + head[3:]):
        (tmp_path / "broken.jpg").write_bytes(broken)
        with pytest.raises(DatasetError, match=r"broken.jpg: (corrupt or )?truncated JPEG"):
            jpeg_size(tmp_path / "broken.jpg")


# ---------------------------------------------------------------------------------------------- errors
# Each case builds a broken layout under root, then triggers the error; the message must name the file.


def _case_root_missing(root):
    return root / "nowhere", lambda: AntiUAVDataset(root / "nowhere", "train")


def _case_unknown_split(root):
    return root, lambda: AntiUAVDataset(root, "training")


def _case_split_missing(root):
    write_sequence(root, "train", "s")
    return root / "val", lambda: AntiUAVDataset(root, "val")


def _case_empty_split(root):
    (root / "test").mkdir()
    return root / "test", lambda: AntiUAVDataset(root, "test")


def _case_folder_without_labels(root):
    write_sequence(root, "train", "a")
    (root / "train" / "b" / "infrared").mkdir(parents=True)
    return root / "train" / "b", lambda: AntiUAVDataset(root, "train")


def _case_missing_label_json(root):
    write_sequence(root, "train", "s")
    (root / "train" / "s" / "visible.json").unlink()
    return root / "train" / "s" / "visible.json", lambda: AntiUAVDataset(root, "train").validate()


def _case_missing_video(root):
    write_sequence(root, "train", "s")
    (root / "train" / "s" / "infrared.mp4").unlink()
    return root / "train" / "s" / "infrared.mp4", lambda: AntiUAVDataset(root, "train").validate()


def _case_unreadable_video(root):
    write_sequence(root, "train", "s")
    (root / "train" / "s" / "visible.mp4").write_bytes(b"definitely not an mp4" * 10)
    return root / "train" / "s" / "visible.mp4", lambda: AntiUAVDataset(root, "train").validate()


def _case_zero_frame_video(root):
    write_sequence(root, "train", "s")
    # an empty mp4 does not open at all; an empty AVI (FFmpeg probes the content, not the name) opens
    write_video(root / "empty.avi", 0, IR_SIZE).replace(root / "train" / "s" / "infrared.mp4")
    return root / "train" / "s" / "infrared.mp4", lambda: AntiUAVDataset(root, "train").validate()


def _case_label_count_vs_video(root):
    write_sequence(root, "train", "s", n=6)
    write_labels(root / "train" / "s" / "visible.json", default_labels(5, RGB_SIZE))
    return root / "train" / "s" / "visible.json", lambda: AntiUAVDataset(root, "train").validate()


def _case_invalid_json(root):
    write_sequence(root, "train", "s")
    (root / "train" / "s" / "infrared.json").write_text('{"exist": [1, 0,')
    return root / "train" / "s" / "infrared.json", lambda: AntiUAVDataset(root, "train")["s"].track(
        "infrared"
    )


def _case_bad_exist_value(root):
    write_sequence(root, "train", "s", n=3)
    write_labels(
        root / "train" / "s" / "infrared.json", {"exist": [1, 0, 3], "gt_rect": [[1, 1, 1, 1], [], []]}
    )
    return root / "train" / "s" / "infrared.json", lambda: AntiUAVDataset(root, "train").validate()


def _case_short_box(root):
    write_sequence(root, "train", "s", n=2)
    write_labels(root / "train" / "s" / "visible.json", {"exist": [1, 1], "gt_rect": [[1, 1, 1, 1], [0]]})
    return root / "train" / "s" / "visible.json", lambda: AntiUAVDataset(root, "train").validate()


def _case_negative_size(root):
    write_sequence(root, "train", "s", n=2)
    write_labels(root / "train" / "s" / "visible.json", {"exist": [0, 1], "gt_rect": [[], [5, 5, 4, -1]]})
    return root / "train" / "s" / "visible.json", lambda: AntiUAVDataset(root, "train").validate()


def _case_frames_gap(root):
    write_sequence(root, "train", "s", n=5, form="frames")
    (root / "train" / "s" / "visible" / "000003.jpg").unlink()
    return root / "train" / "s" / "visible", lambda: AntiUAVDataset(root, "train").validate()


def _case_frames_bad_name(root):
    write_sequence(root, "train", "s", n=3, form="frames")
    (root / "train" / "s" / "infrared" / "000002.jpg").rename(root / "train" / "s" / "infrared" / "2.jpg")
    return root / "train" / "s" / "infrared", lambda: AntiUAVDataset(root, "train").validate()


def _case_frames_not_jpeg(root):
    write_sequence(root, "train", "s", n=2, form="frames")
    (root / "train" / "s" / "infrared" / "000001.jpg").write_bytes(b"\x89PNG not a jpeg")
    return root / "train" / "s" / "infrared" / "000001.jpg", lambda: AntiUAVDataset(root, "train").validate()


def _case_frames_size_changes(root):
    write_sequence(root, "train", "s", n=3, form="frames")
    cv2.imwrite(str(root / "train" / "s" / "visible" / "000002.jpg"), np.zeros((8, 8, 3), np.uint8))
    return root / "train" / "s" / "visible", lambda: list(
        AntiUAVDataset(root, "train")["s"].frames("visible")
    )


def _case_empty_frames_folder(root):
    write_sequence(root, "train", "s", n=2)
    (root / "train" / "s" / "infrared.mp4").unlink()
    (root / "train" / "s" / "infrared").mkdir()
    return root / "train" / "s" / "infrared", lambda: AntiUAVDataset(root, "train").validate()


ERROR_CASES = [
    (_case_root_missing, "dataset root does not exist"),
    (_case_unknown_split, "unknown split 'training'"),
    (_case_split_missing, "split folder does not exist"),
    (_case_empty_split, "split has no sequence folders"),
    (_case_folder_without_labels, "has neither infrared.json nor visible.json"),
    (_case_missing_label_json, "label file does not exist"),
    (_case_missing_video, "video missing"),
    (_case_unreadable_video, "cannot be opened"),
    (_case_zero_frame_video, "reports 0 frames"),
    (_case_label_count_vs_video, "5 labelled frames, but"),
    (_case_invalid_json, "invalid JSON at line 1"),
    (_case_bad_exist_value, "frame 2: 'exist' value 3 is not 0 or 1"),
    (_case_short_box, "frame 1: present (exist=1) but gt_rect is [0]"),
    (_case_negative_size, "frame 1: gt_rect [5, 5, 4, -1] has a negative width or height"),
    (_case_frames_gap, "gap: 000003.jpg is missing"),
    (_case_frames_bad_name, "'2.jpg' is not named by 6 digits"),
    (_case_frames_not_jpeg, "not a JPEG file"),
    (_case_frames_size_changes, "frame 1 decodes to 8x8, the stream's size is 40x30"),
    (_case_empty_frames_folder, "has no .jpg frames"),
]


@pytest.mark.parametrize(("build", "message"), ERROR_CASES, ids=[c[0].__name__[6:] for c in ERROR_CASES])
def test_errors_name_the_file(tmp_path, build, message):
    named, trigger = build(tmp_path)
    with pytest.raises(DatasetError) as info:
        trigger()
    text = str(info.value)
    assert str(named) in text, text
    assert message in text, text


def test_label_count_error_names_both_files_and_numbers(tmp_path):
    named, trigger = _case_label_count_vs_video(tmp_path)
    with pytest.raises(DatasetError) as info:
        trigger()
    text = str(info.value)
    assert f"{named}: 5 labelled frames, but {named.with_suffix('.mp4')} has 6 frames" in text


def test_decoding_that_ends_before_the_header_count_is_an_error(tmp_path):
    write_sequence(tmp_path, "train", "s", n=4)
    seq = AntiUAVDataset(tmp_path, "train")["s"]
    stream = seq.track("infrared").stream
    longer = video.StreamInfo(stream.path, "mp4", 6, stream.frame_size, stream.fps)
    with pytest.raises(DatasetError, match="decoding stopped at frame 4; the header reports 6") as info:
        list(video.iter_frames(longer))
    assert str(stream.path) in str(info.value)


def test_import_is_light():
    code = "import sys, uavfuse.data; print(sorted(m for m in ('torch', 'lightning') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
