"""The trained study's manifest and its handle: parts merged, stale parts refused, clear errors."""

import json
import math

import pytest

from uavfuse.errors import ConfigError
from uavfuse.fusion.methods import Method
from uavfuse.workflow.artifacts import ArtifactStore
from uavfuse.workflow.trained import (
    MissingTrainedError,
    TrainedSeed,
    manifest_dir,
    write_detect_track,
    write_gate,
    write_streams,
    write_theta,
)

MODALITIES = ("infrared", "visible")
SPLITS = ("train", "val", "test")


def artifact(store, stage, **config):
    return store.get_or_build(stage, config, lambda work: {"seconds": 2.0, "frames": 4})[0]


def trained_study(root, version=0):
    """A study's artifacts (empty payloads) and the streams and vacuous gate parts of seed 0."""
    store = ArtifactStore(root)
    stages = {
        m: {
            s: artifact(store, s, modality=m, version=version) for s in ("baseline", "gaussian", "evidential")
        }
        for m in MODALITIES
    }
    records = {
        s: {m: artifact(store, "records", split=s, modality=m, v=version) for m in MODALITIES} for s in SPLITS
    }
    how = {m: {"precision": "32-true", "accelerator": "cpu", "git_sha": "abc"} for m in MODALITIES}
    write_streams(root, "demo", 0, stages, records, how)
    gate = artifact(store, "gate", version=version)
    write_gate(root, "demo", 0, "vacuous", gate, records["train"])
    return stages, records, gate


def test_the_parts_open_as_one_seed(tmp_path):
    stages, records, gate = trained_study(tmp_path)
    inputs = {f"{s}/{m}": records[s][m].key for s in ("val", "test") for m in MODALITIES}
    write_theta(tmp_path, "demo", 0, Method("dbf", 1.0, "vacuous"), theta=0.35, inputs=inputs, run_id="r1")
    write_theta(
        tmp_path,
        "demo",
        0,
        Method("gated", 1.0, "vacuous"),
        theta=0.6,
        inputs={**inputs, "gate": gate.key},
        run_id="r2",
    )
    seed = TrainedSeed.open(tmp_path, "demo", 0)
    assert seed.modalities == MODALITIES
    assert seed.detector("visible") == stages["visible"]["evidential"]
    assert list(seed.stages("infrared")) == ["baseline", "gaussian", "evidential"]
    assert seed.records("val", "infrared") == records["val"]["infrared"]
    assert seed.gate("vacuous") == gate and seed.trained("visible")["precision"] == "32-true"
    assert seed.theta(Method("dbf", 1, "vacuous")) == (0.35, "r1")
    assert seed.theta(Method("gated", 1.0, "vacuous")) == (0.6, "r2")
    opened = seed.seed_artifacts(["vacuous"])
    assert opened.records == records and opened.gates == {"vacuous": gate}
    assert opened.seconds_per_frame("test") == {"infrared": 0.5, "visible": 0.5}
    assert not list(manifest_dir(tmp_path, "demo", 0).glob(".*"))  # no temp file left behind


def test_a_study_never_trained_names_the_study_the_seed_and_the_command(tmp_path):
    with pytest.raises(
        MissingTrainedError, match=r"study demo, seed 3: its trained streams not in .*; make run"
    ):
        TrainedSeed.open(tmp_path, "demo", 3)


def test_what_was_calibrated_or_trained_on_other_records_is_missing(tmp_path):
    _, records, _ = trained_study(tmp_path)
    inputs = {f"{s}/{m}": records[s][m].key for s in ("val", "test") for m in MODALITIES}
    write_theta(tmp_path, "demo", 0, Method("abf", 1.0, "vacuous"), theta=0.4, inputs=inputs, run_id="r1")
    assert TrainedSeed.open(tmp_path, "demo", 0).theta(Method("abf", 1.0, "vacuous")) == (0.4, "r1")
    trained_study(tmp_path, version=1)  # retrained: new records, a new gate; the θ part is stale
    seed = TrainedSeed.open(tmp_path, "demo", 0)
    with pytest.raises(
        MissingTrainedError, match=r"θ_cls calibrated on val for method abf, λ 1, encoding vacuous"
    ):
        seed.theta(Method("abf", 1.0, "vacuous"))
    with pytest.raises(MissingTrainedError, match="method dbf"):
        seed.theta(Method("dbf", 1.0, "vacuous"))
    with pytest.raises(MissingTrainedError, match="a gate for encoding objectness"):
        seed.gate("objectness")
    write_gate(tmp_path, "demo", 0, "objectness", seed.gate("vacuous"), records["train"])  # the old records
    with pytest.raises(MissingTrainedError, match="a gate for encoding objectness trained on its records"):
        TrainedSeed.open(tmp_path, "demo", 0).gate("objectness")


def test_a_deleted_artifact_or_a_corrupt_part_is_named(tmp_path):
    stages, _, _ = trained_study(tmp_path)
    gone = stages["visible"]["evidential"]
    (gone.path / "meta.json").unlink()
    with pytest.raises(
        MissingTrainedError, match=rf"the visible evidential stage \(artifact evidential/{gone.key}\)"
    ):
        TrainedSeed.open(tmp_path, "demo", 0).detector("visible")
    part = manifest_dir(tmp_path, "demo", 0) / "gate-vacuous.json"
    part.write_text("{not json")
    with pytest.raises(ConfigError, match=r"gate-vacuous\.json: not a readable manifest part"):
        TrainedSeed.open(tmp_path, "demo", 0)


def test_the_detect_track_part_holds_the_trackers_and_thresholds_of_the_current_detectors(tmp_path):
    stages, _, _ = trained_study(tmp_path)
    store = ArtifactStore(tmp_path)
    trackers = {
        m: {s: artifact(store, f"tracker_{s}", m=m) for s in ("siamcar", "verify")} for m in MODALITIES
    }
    rows = [{"method": "dbf", "configuration": "detect_track_peak", "cls_det": 0.3, "loc_det": math.inf,
             "cls_trk": 0.5, "loc_trk": 0.2}]  # fmt: skip
    detectors = {m: stages[m]["evidential"] for m in MODALITIES}
    write_detect_track(tmp_path, "demo", 0, trackers, detectors, rows)
    seed = TrainedSeed.open(tmp_path, "demo", 0)
    assert seed.trackers("visible") == trackers["visible"]
    assert seed.thresholds("dbf", "detect_track_peak") == {k: v for k, v in rows[0].items() if "_" in k}
    with pytest.raises(
        MissingTrainedError,
        match="thresholds for ir under detect_track_peak not in .*; make run EXP=detect_track builds it",
    ):
        seed.thresholds("ir", "detect_track_peak")
    trained_study(tmp_path, version=1)  # the detectors retrained: the trackers stand on the old ones
    with pytest.raises(MissingTrainedError, match="trackers built on its current detectors"):
        TrainedSeed.open(tmp_path, "demo", 0).trackers("visible")
    assert (
        json.loads((manifest_dir(tmp_path, "demo", 0) / "detect_track.json").read_text())["thresholds"]
        == rows
    )
