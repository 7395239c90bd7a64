"""End to end through the console script, in-process: the detect-track study on the smoke study's main
job (a copy of the session's shared one, ``smoke_study``) trains its trackers once and writes its report;
``uavfuse detect`` tracks with them; SiamCAR's architecture runs from a local checkpoint.
"""

import json
import subprocess
import sys

import pandas as pd
import pytest
from smoke_study import artifact_dirs, first_test_sequence, new_stages, runs
from study_factory import run_cli as uavfuse

from uavfuse.workflow.artifacts import ArtifactStore

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def detect_track_job(main_job):
    """The smoke detect-track study on the main job: (root, artifact folders before it)."""
    trained = set(artifact_dirs(main_job))
    uavfuse("run", "experiment=smoke", "task=detect_track")
    return main_job, trained


def test_the_detect_track_study_trains_trackers_once_and_writes_its_report(detect_track_job, capsys):
    main_job, trained = detect_track_job
    built = set(artifact_dirs(main_job))
    stages = new_stages(main_job, trained)
    assert stages == {"records", *(f"tracker_{s}" for s in ("siamcar", "gaussian", "evidential", "verify"))}
    out = main_job / "reports" / "detect_track"
    tidy = pd.read_csv(out / "tables" / "detect_track.csv")
    assert list(tidy.columns) == ["configuration", "data", "method", "split", "metric", "mean", "std", "n"]
    assert set(tidy.configuration) == {
        "detect",
        "detect_gates_peak",
        "detect_gates_verify",
        "detect_track_peak",
        "detect_track_verify",
    }
    assert set(tidy.data) == {"default", "reappearance"} and set(tidy.method) == {"ir", "rgb", "dbf"}
    assert set(tidy.metric) == {"acc", "miou", "track_share", "switches_per_100"} and set(tidy.n) == {2}
    for ext in ("md", "tex"):
        assert (out / "tables" / f"detect_track.{ext}").is_file()
    assert len(list((out / "figures").glob("signals_*.png"))) == 6
    text = (out / "findings.md").read_text()
    assert "## Which explanation the numbers support" in text and "## Calibration support" in text
    diff = pd.read_csv(out / "tables" / "differences.csv")
    assert {"data", "configuration", "arm_a", "arm_b", "mean", "ci_lo", "ci_hi", "q", "verdict"} <= set(diff)
    assert "detect-track vs detect" in set(diff.family)
    per_sequence = pd.read_csv(out / "per_sequence.csv")
    assert set(per_sequence.configuration) >= {"detect", "detect_track_peak"}
    # detect-only on the study's own data is the main study's decision: its test Acc, seed for seed
    evals = runs(main_job, "smoke")
    main_acc = evals[evals["tags.encoding"] == "vacuous"].groupby("tags.fusion")["metrics.test/acc"].mean()
    detect = tidy[(tidy.configuration == "detect") & (tidy.data == "default") & (tidy.metric == "acc")]
    detect = detect[detect.split == "test"].set_index("method")["mean"]
    pd.testing.assert_series_equal(
        detect.sort_index(), main_acc[detect.index].sort_index(), check_names=False
    )
    assert len(runs(main_job, "smoke", "detect_track")) == 1
    capsys.readouterr()
    uavfuse("run", "experiment=smoke", "task=detect_track")  # a rerun trains nothing
    assert "tracker siamcar  starts" not in capsys.readouterr().out and set(artifact_dirs(main_job)) == built


def test_detect_with_tracking_runs_the_detect_track_studys_trackers_and_thresholds(
    detect_track_job, tmp_path
):
    main_job, _ = detect_track_job
    folder = first_test_sequence(main_job)
    built = set(artifact_dirs(main_job))
    uavfuse(
        "detect", f"sequence={folder}", "study=smoke", "tracking=verify", "video=false", f"out={tmp_path}"
    )
    rows = [json.loads(line) for line in (tmp_path / "frames.jsonl").read_text().splitlines()]
    assert rows and {r["state"] for r in rows} <= {"DETECT", "TRACK"}
    assert set(artifact_dirs(main_job)) == built  # the study's trackers, nothing trained


# Runs `uavfuse detect` twice in one fresh process (without and with tracking) where importing Lightning or
# MLflow fails: the command must need neither.
WITHOUT_TRAINING_FRAMEWORK = """
import importlib.abc, sys

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("lightning", "mlflow"):
            raise ImportError(f"uavfuse detect imported {name}")

sys.meta_path.insert(0, Refuse())
from uavfuse.cli import main

out, *args = sys.argv[1:]
for tracking in ([], ["tracking=peak"]):
    sys.argv = ["uavfuse", "detect", *args, *tracking, f"out={out}/{len(tracking)}"]
    main()
"""


def test_detect_with_and_without_tracking_imports_no_training_framework(detect_track_job, tmp_path):
    main_job, _ = detect_track_job
    folder = first_test_sequence(main_job)
    args = [f"sequence={folder}", "study=smoke", "video=false", "device=cpu"]
    done = subprocess.run(
        [sys.executable, "-c", WITHOUT_TRAINING_FRAMEWORK, str(tmp_path), *args],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    plain, tracked = (json.loads((tmp_path / str(n) / "summary.json").read_text()) for n in (0, 1))
    assert plain["tracking"] is None and plain["theta_source"].startswith("mlflow run ")
    assert tracked["tracking"] == "peak" and "thresholds" in tracked


def test_the_detect_track_study_runs_siamcars_architecture_from_a_local_checkpoint(
    main_job, tmp_path, monkeypatch, capsys
):
    import torch

    from uavfuse.tracker.model import siamcar_tracker
    from uavfuse.workflow import networks

    # SiamCAR's strides and geometry at tiny widths: a full ResNet-50 would take minutes per frame here
    tiny = {"width": 8, "blocks": (1, 1, 1, 1), "adjusted": 32}
    monkeypatch.setattr(
        networks, "siamcar_tracker", lambda activation, **heads: siamcar_tracker(activation, **tiny, **heads)
    )
    body = {
        k: v + 0.01 if v.is_floating_point() else v
        for k, v in siamcar_tracker(**tiny).backbone.body.state_dict().items()
    }
    checkpoint = tmp_path / "resnet50.model"
    torch.save(body, checkpoint)
    before = set(artifact_dirs(main_job))
    args = ["experiment=smoke", "task=detect_track", "seeds=[0]", "detect_track.data=[default]",
            "detect_track.methods=[ir]", "detect_track.configurations=[detect,detect_track_verify]",
            f"detect_track.checkpoint={checkpoint}", f"detect_track.out={tmp_path / 'report'}"]  # fmt: skip
    uavfuse("run", *args, "detect_track.backbone=resnet50")
    assert "trackers (resnet50)" in capsys.readouterr().out
    store = ArtifactStore(main_job / "artifacts")
    new = [p for p in (main_job / "artifacts").glob("tracker_*/*") if p.is_dir() and p.name not in before]
    assert len(new) == 4 * 2  # four stages per stream
    first = next(p for p in new if p.parent.name == "tracker_siamcar")
    artifact = store.find("tracker_siamcar", first.name)
    assert artifact.meta["result"]["tracker"]["backbone"] == "resnet50"
    weights = torch.load(first / "weights.pt", weights_only=True)
    loaded = weights["backbone.body.conv1.weight"]
    torch.testing.assert_close(loaded, body["conv1.weight"])  # loaded, then kept frozen
    tidy = pd.read_csv(tmp_path / "report" / "tables" / "detect_track.csv")
    assert set(tidy.configuration) == {"detect", "detect_gates_verify", "detect_track_verify"}
    assert set(tidy.method) == {"ir"}
    assert set(tidy.n) == {1}
    with pytest.raises(SystemExit):
        uavfuse("run", *args, "detect_track.backbone=detector")
    assert "detect_track.checkpoint holds SiamCAR's weights" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        uavfuse(
            "run", *args, "detect_track.backbone=resnet50", f"detect_track.checkpoint={tmp_path / 'no.pth'}"
        )
    assert f"detect_track.checkpoint: {tmp_path / 'no.pth'}: no such file" in capsys.readouterr().err
