"""Writing the layout: reader round trip, determinism, idempotent re-runs, refusal and atomicity."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from omegaconf import OmegaConf

from uavfuse.data import AntiUAVDataset, read_attributes_sidecar
from uavfuse.data.synth import generate_dataset, generate_sequence
from uavfuse.data.synth import writer as writer_module
from uavfuse.data.synth.config import as_synth_config, config_hash
from uavfuse.errors import DatasetError

CONF = Path(__file__).resolve().parents[2] / "conf"
SPLITS = ("train", "val", "test")


def tiny(**overrides):
    cfg = OmegaConf.merge(OmegaConf.load(CONF / "synth" / "tiny.yaml"), overrides)
    return as_synth_config(cfg)


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def denoised(frames: np.ndarray) -> np.ndarray:
    return np.stack([cv2.GaussianBlur(f, (0, 0), 2.0) for f in frames.astype(np.float32)])


def test_round_trip_through_the_reader(tmp_path):
    cfg = tiny(splits={"train": 3, "val": 1, "test": 1}, presence={"ov_share": 0.5, "oc_share": 0.5})
    summary = generate_dataset(cfg, tmp_path / "ds", progress=False)
    assert summary.created and summary.config_hash == config_hash(cfg)
    sidecar = read_attributes_sidecar(tmp_path / "ds" / "attributes.csv")
    for split in SPLITS:
        ds = AntiUAVDataset(tmp_path / "ds", split)
        ds.validate()
        assert list(ds.names) == summary.splits[split]
        for index, seq in enumerate(ds):
            mem = generate_sequence(cfg, split, index)  # what the generator made, in memory
            assert seq.name == mem.name
            assert seq.attributes == mem.attributes == sidecar[seq.name]
            for modality in ("infrared", "visible"):
                track, lab = seq.track(modality), mem.labels[modality]
                np.testing.assert_array_equal(track.exist, lab.exist)
                np.testing.assert_array_equal(track.boxes, lab.boxes)  # NaN rows where absent
                assert track.frame_size == lab.frame_size
                decoded = np.stack(list(seq.frames(modality)))
                rendered = mem.frames[modality]
                assert decoded.shape == rendered.shape
                # mp4v is lossy and drops much of the sensor noise: compare the denoised images
                assert np.abs(denoised(decoded) - denoised(rendered)).mean() < 4.0
                # channel order survives (written BGR, read back RGB): per-channel means agree
                np.testing.assert_allclose(
                    decoded.mean(axis=(0, 1, 2)), rendered.mean(axis=(0, 1, 2)), atol=5
                )


def test_same_seed_gives_identical_files_other_seed_differs(tmp_path):
    cfg = tiny()
    generate_dataset(cfg, tmp_path / "a", progress=False)
    generate_dataset(cfg, tmp_path / "b", progress=False, num_workers=2)
    a, b = files(tmp_path / "a"), files(tmp_path / "b")
    assert a.keys() == b.keys()
    for name in a:
        if not name.endswith(".mp4"):
            assert a[name] == b[name], name
    for split in SPLITS:
        for sa, sb in zip(
            AntiUAVDataset(tmp_path / "a", split), AntiUAVDataset(tmp_path / "b", split), strict=True
        ):
            for modality in ("infrared", "visible"):
                np.testing.assert_array_equal(
                    np.stack(list(sa.frames(modality))), np.stack(list(sb.frames(modality)))
                )
    generate_dataset(tiny(seed=1), tmp_path / "c", progress=False)
    c = files(tmp_path / "c")
    labels = [n for n in a if n.endswith(".json") and n != "synth.json"]
    assert any(a[n] != c[n] for n in labels)


def test_rerun_is_a_noop_and_a_different_config_needs_overwrite(tmp_path):
    root = tmp_path / "ds"
    first = generate_dataset(tiny(), root, progress=False)
    stamps = {p: p.stat().st_mtime_ns for p in root.rglob("*")}
    again = generate_dataset(tiny(), root, progress=False)
    assert not again.created
    assert {p: p.stat().st_mtime_ns for p in root.rglob("*")} == stamps
    assert (again.splits, again.frames, again.presence) == (first.splits, first.frames, first.presence)
    with pytest.raises(DatasetError, match="overwrite=true"):
        generate_dataset(tiny(seed=2), root, progress=False)
    replaced = generate_dataset(tiny(seed=2), root, overwrite=True, progress=False)
    assert replaced.created
    assert json.loads((root / "synth.json").read_text())["config_hash"] == config_hash(tiny(seed=2))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp or trash left


def test_incomplete_dataset_is_detected(tmp_path):
    root = tmp_path / "ds"
    generate_dataset(tiny(), root, progress=False)
    next(root.rglob("visible.mp4")).unlink()
    with pytest.raises(DatasetError, match="incomplete"):
        generate_dataset(tiny(), root, progress=False)
    assert generate_dataset(tiny(), root, overwrite=True, progress=False).created


def test_refuses_to_touch_a_folder_it_did_not_generate(tmp_path):
    root = tmp_path / "real"
    root.mkdir()
    (root / "keep.txt").write_text("not ours")
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match="not a synthetic dataset"):
            generate_dataset(tiny(), root, overwrite=overwrite, progress=False)
    assert (root / "keep.txt").read_text() == "not ours"
    (tmp_path / "empty").mkdir()
    assert generate_dataset(tiny(), tmp_path / "empty", progress=False).created


def _crash_after(monkeypatch, calls: int):
    real = writer_module.write_sequence
    count = {"n": 0}

    def flaky(*args):
        count["n"] += 1
        if count["n"] > calls:
            raise RuntimeError("disk on fire")
        return real(*args)

    monkeypatch.setattr(writer_module, "write_sequence", flaky)


def test_a_crash_leaves_no_dataset_behind(tmp_path, monkeypatch):
    _crash_after(monkeypatch, 2)
    with pytest.raises(RuntimeError, match="disk on fire"):
        generate_dataset(tiny(), tmp_path / "ds", progress=False)
    assert list(tmp_path.iterdir()) == []


def test_a_crash_while_overwriting_keeps_the_old_dataset(tmp_path, monkeypatch):
    root = tmp_path / "ds"
    generate_dataset(tiny(), root, progress=False)
    before = files(root)
    _crash_after(monkeypatch, 1)
    with pytest.raises(RuntimeError):
        generate_dataset(tiny(seed=3), root, overwrite=True, progress=False)
    assert files(root) == before
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]
    monkeypatch.undo()
    assert not generate_dataset(tiny(), root, progress=False).created  # still complete and current


def test_manifest_records_config_and_sequences(tmp_path):
    cfg = tiny()
    summary = generate_dataset(cfg, tmp_path / "ds", progress=False)
    manifest = json.loads((tmp_path / "ds" / "synth.json").read_text())
    assert manifest["format"] == "uavfuse-synth"
    assert as_synth_config(manifest["config"]) == cfg
    assert [r["name"] for r in manifest["sequences"]] == [n for s in SPLITS for n in summary.splits[s]]
    assert sum(summary.frames.values()) == sum(r["n_frames"] for r in manifest["sequences"]) == 48
    assert set(summary.presence) == {"infrared", "visible"}
