"""Stage driver: one end-to-end smoke run of every stage on the tiny synthetic split (conf/synth/tiny),
then artifact reuse, key changes, fingerprints and resume after a kill on top of it."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import mlflow
import pytest
import torch
from hydra import compose, initialize_config_dir
from lightning.pytorch.callbacks import Callback
from omegaconf import OmegaConf

from uavfuse.config import register_configs
from uavfuse.data import AntiUAVDataset
from uavfuse.data.fingerprint import dataset_fingerprint
from uavfuse.data.synth.config import as_synth_config
from uavfuse.data.synth.writer import generate_dataset
from uavfuse.detector import precision as P
from uavfuse.errors import ConfigError, DatasetError
from uavfuse.records.schema import read_records
from uavfuse.workflow.artifacts import ArtifactStore, MissingArtifactError
from uavfuse.workflow.inference import infer_stream
from uavfuse.workflow.networks import WEIGHTS_FILE, load_gate, load_stage_model
from uavfuse.workflow.training import train_gate, train_stream

pytestmark = pytest.mark.slow  # trains detector stages

CONF = Path(__file__).resolve().parents[2] / "conf"


def smoke_config(root: Path, tmp: Path):
    """The group presets composed from conf/ (train=smoke, model=tiny at width 0.125, trainer=cpu) plus
    a data group for the tiny synthetic split (64x96 input, as experiments/smoke) and an MLflow logger."""
    overrides = [
        "train=smoke",
        "model=tiny",
        "trainer=cpu",
        "experiment=smoke",
        "model.anchors=auto",
        "model.anchors_per_level=2",  # the tiny split has only 5 distinct box sizes
    ]
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    data = {"root": str(root), "img_size": [64, 96], "num_workers": 0, "cache_dir": str(tmp / "cache")}
    cfg.data = OmegaConf.merge(cfg.data, data)
    cfg.logger.tracking_uri = f"sqlite:///{tmp / 'mlflow.db'}"
    cfg.trainer.progress_bar = False
    cfg.trainer.log_every_n_steps = 1
    return cfg


class CountFits(Callback):
    """Global step and EMA update count at the start of every fit."""

    def __init__(self) -> None:
        self.starts: list[int] = []
        self.ema_updates: list[int] = []

    def on_train_start(self, trainer, pl_module) -> None:
        self.starts.append(trainer.global_step)
        self.ema_updates.append(pl_module.ema.updates)


class SimulatedKill(RuntimeError):
    pass


class KillAt(Callback):
    """Raise once ``stage`` reaches optimizer step ``step`` (a simulated kill; not KeyboardInterrupt,
    which Lightning turns into a graceful shutdown and process exit)."""

    def __init__(self, stage: str, step: int) -> None:
        self.stage, self.step = stage, step

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if pl_module.stage == self.stage and trainer.global_step == self.step:
            raise SimulatedKill(f"killed at step {self.step}")


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth") / "tiny"
    generate_dataset(as_synth_config(OmegaConf.load(CONF / "synth" / "tiny.yaml")), root, progress=False)
    return root


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, synth_root):
    """Train every stage of both streams, write train/test records and train the gate (timed)."""
    tmp = tmp_path_factory.mktemp("smoke")
    cfg = smoke_config(synth_root, tmp)
    store = ArtifactStore(tmp / "artifacts")
    started = time.perf_counter()
    streams = {m: train_stream(cfg, m, 0, store) for m in ("infrared", "visible")}
    records = {m: infer_stream(cfg, m, "train", streams[m]["evidential"], store) for m in streams}
    test_records = infer_stream(cfg, "infrared", "test", streams["infrared"]["evidential"], store)
    gate = train_gate(cfg, 0, records, store)
    seconds = time.perf_counter() - started
    return {
        "cfg": cfg,
        "store": store,
        "streams": streams,
        "records": records,
        "test": test_records,
        "gate": gate,
        "seconds": seconds,
        "tmp": tmp,
    }


@pytest.mark.slow
def test_smoke_trains_every_stage_and_writes_records(smoke):
    streams = smoke["streams"]
    for stages in streams.values():
        assert list(stages) == ["baseline", "gaussian", "evidential"]
        for stage, art in stages.items():
            result = art.meta["result"]
            assert (
                result["global_step"]
                == result["total_steps"]
                == {"baseline": 8, "gaussian": 6, "evidential": 4}[stage]
            )
            assert 0.0 <= result["val_ap50"] <= 1.0 and result["train_images_per_s"] > 0
            assert not list(art.path.glob("*.ckpt"))  # only the weights are kept
            state = torch.load(art.path / WEIGHTS_FILE, weights_only=True)
            model = load_stage_model(art)
            assert set(state) == set(model.state_dict())
        assert stages["baseline"].meta["result"]["model"]["anchors"] != stages["baseline"].meta["upstream"]
        assert stages["gaussian"].meta["upstream"] == {"baseline": stages["baseline"].key}
        assert stages["evidential"].meta["upstream"] == {"gaussian": stages["gaussian"].key}
    assert streams["infrared"]["baseline"].key != streams["visible"]["baseline"].key
    train = AntiUAVDataset(smoke["cfg"].data.root, "train")
    train_ir = read_records(smoke["records"]["infrared"].path)
    assert len(train_ir) == sum(seq.num_frames for seq in train)
    assert train_ir["sequence"].unique().tolist() == list(train.names)
    attrs = train[0].attributes
    first = train_ir[train_ir["sequence"] == train.names[0]].iloc[0]
    assert [first[flag] for flag in ("TC", "FM", "SV", "LI", "LR", "OV", "OC")] == [
        attrs[flag] for flag in ("TC", "FM", "SV", "LI", "LR", "OV", "OC")
    ]
    test_ir = read_records(smoke["test"].path)
    assert len(test_ir) == sum(seq.num_frames for seq in AntiUAVDataset(smoke["cfg"].data.root, "test"))
    n_train = len(train_ir)
    gate = load_gate(smoke["gate"])
    assert (
        smoke["gate"].meta["result"]["frames"] == n_train and sum(p.numel() for p in gate.parameters()) == 97
    )
    # every stage is one MLflow run with the tags the report reads
    runs = mlflow.MlflowClient(smoke["cfg"].logger.tracking_uri).search_runs(
        [
            mlflow.MlflowClient(smoke["cfg"].logger.tracking_uri)
            .get_experiment_by_name(smoke["cfg"].logger.experiment_name)
            .experiment_id
        ]
    )
    tags = {
        (r.data.tags["modality"] if "modality" in r.data.tags else "-", r.data.tags["stage"]) for r in runs
    }
    assert tags == {(m, s) for m in streams for s in ("baseline", "gaussian", "evidential")} | {("-", "gate")}
    print(f"\nsmoke run (2 streams x 3 stages + 3 record sets + gate): {smoke['seconds']:.1f} s")


def test_second_call_reuses_artifacts(smoke):
    counter = CountFits()
    again = train_stream(smoke["cfg"], "infrared", 0, smoke["store"], callbacks=[counter])
    assert counter.starts == []
    assert {s: a.key for s, a in again.items()} == {s: a.key for s, a in smoke["streams"]["infrared"].items()}
    assert train_gate(smoke["cfg"], 0, smoke["records"], smoke["store"]).key == smoke["gate"].key


def test_evidential_stage_changes_only_the_evidence_head(smoke):
    stages = smoke["streams"]["visible"]
    gaussian = torch.load(stages["gaussian"].path / WEIGHTS_FILE, weights_only=True)
    evidential = torch.load(stages["evidential"].path / WEIGHTS_FILE, weights_only=True)
    extra = sorted(set(evidential) - set(gaussian))
    assert extra and all(k.startswith("model.24.evi.") for k in extra)
    changed = [k for k in gaussian if not torch.equal(gaussian[k], evidential[k])]
    assert changed == []


def test_key_changes_with_stage_settings(smoke):
    cfg = smoke["cfg"].copy()
    cfg.train.evidential.optim.lr0 = 5e-4
    counter = CountFits()
    out = train_stream(cfg, "infrared", 0, smoke["store"], callbacks=[counter])
    assert counter.starts == [0]  # only the evidential stage trains again
    assert out["gaussian"].key == smoke["streams"]["infrared"]["gaussian"].key
    assert out["evidential"].key != smoke["streams"]["infrared"]["evidential"].key


def test_keys_survive_moved_data_and_a_moved_checkout(smoke, tmp_path, monkeypatch):
    """A copy of the dataset elsewhere, read from another working directory, reuses every artifact."""
    copy = tmp_path / "elsewhere" / "tiny"
    shutil.copytree(smoke["cfg"].data.root, copy)
    cfg = smoke["cfg"].copy()
    cfg.data.root = str(copy)
    monkeypatch.chdir(tmp_path)
    counter = CountFits()
    out = train_stream(cfg, "infrared", 0, smoke["store"], callbacks=[counter])
    assert counter.starts == [] and {s: a.key for s, a in out.items()} == {
        s: a.key for s, a in smoke["streams"]["infrared"].items()
    }
    assert dataset_fingerprint(copy) == dataset_fingerprint(smoke["cfg"].data.root)


def test_precision_auto_is_resolved_into_the_key_meta_and_run(smoke, monkeypatch):
    """``auto`` is keyed as what it resolves to: on a (simulated) AMX CPU where bf16 measures faster it
    finds the smoke run's bf16-mixed stages, while 32-true (a CPU without AMX) is another key, so the
    two machines never share a cached stage. Meta and MLflow run record the precision used."""
    stages = smoke["streams"]["infrared"]
    result = stages["baseline"].meta["result"]
    assert result["precision"] == "bf16-mixed"
    run = mlflow.MlflowClient(smoke["cfg"].logger.tracking_uri).get_run(result["mlflow_run_id"])
    assert run.data.tags["precision"] == "bf16-mixed" and run.data.params["precision"] == "bf16-mixed"
    monkeypatch.setattr(P, "_auto", {})
    monkeypatch.setattr(P, "cpu_flags", lambda: frozenset({"amx_bf16"}))
    monkeypatch.setattr(P, "step_seconds", lambda model, images, *, bf16: 1.0 if bf16 else 3.0)
    read_only = ArtifactStore(smoke["store"].root, read_only=True)
    cfg = smoke["cfg"].copy()
    cfg.train.precision = "auto"
    found = train_stream(cfg, "infrared", 0, read_only)
    assert {s: a.key for s, a in found.items()} == {s: a.key for s, a in stages.items()}
    cfg.train.precision = "32-true"
    with pytest.raises(MissingArtifactError, match="baseline/"):
        train_stream(cfg, "infrared", 0, read_only)


def _real_layout(root: Path, label: str = '{"exist": [1], "gt_rect": [[1, 2, 3, 4]]}') -> Path:
    for modality in ("infrared", "visible"):
        seq = root / "train" / "seq1"
        seq.mkdir(parents=True, exist_ok=True)
        (seq / f"{modality}.json").write_text(label)
        (seq / f"{modality}.mp4").write_bytes(b"\0\0\0\x18ftypmp42" + bytes(100))
    return root


def test_a_real_dataset_is_fingerprinted_by_content_not_path(tmp_path):
    a, b = _real_layout(tmp_path / "a"), _real_layout(tmp_path / "b")
    assert dataset_fingerprint(a) == dataset_fingerprint(b) and dataset_fingerprint(a).startswith("files:")
    other = _real_layout(tmp_path / "c", '{"exist": [0], "gt_rect": [[]]}')
    assert dataset_fingerprint(other) != dataset_fingerprint(a)
    video = _real_layout(tmp_path / "d")
    (video / "train" / "seq1" / "visible.mp4").write_bytes(b"another video")
    assert dataset_fingerprint(video) != dataset_fingerprint(a)
    with pytest.raises(DatasetError, match="not found"):
        dataset_fingerprint(tmp_path / "missing")


def test_resume_after_kill_continues_global_step(smoke):
    cfg = smoke["cfg"].copy()
    cfg.trainer.checkpoint_every_n_steps = 2  # not part of any key: baseline and gaussian are reused
    cfg.train.evidential.optim.lr0 = 7e-4
    with pytest.raises(SimulatedKill):
        train_stream(cfg, "infrared", 0, smoke["store"], callbacks=[KillAt("evidential", 3)])
    partial = next((smoke["store"].root / "evidential").glob("*.partial"))
    assert torch.load(partial / "last.ckpt", weights_only=True)["global_step"] == 2
    run_id = (partial / "mlflow_run_id.txt").read_text()
    counter = CountFits()
    out = train_stream(cfg, "infrared", 0, smoke["store"], callbacks=[counter])
    assert counter.starts == [2] and counter.ema_updates == [2]  # resumed at step 2 with its EMA state
    result = out["evidential"].meta["result"]
    assert result["global_step"] == 4 and result["mlflow_run_id"] == run_id
    assert not partial.exists() and out["gaussian"].key == smoke["streams"]["infrared"]["gaussian"].key
    client = mlflow.MlflowClient(cfg.logger.tracking_uri)
    kl = {m.step: m.value for m in client.get_metric_history(run_id, "train/kl_weight")}
    per_epoch = out["evidential"].meta["result"]["steps_per_epoch"]  # 24 train frames / batch 8 = 3
    assert per_epoch == 3
    assert kl == pytest.approx({step: min(1.0, step / per_epoch) for step in range(4)})


def test_a_stage_killed_mid_epoch_resumes_to_the_uninterrupted_weights(smoke, tmp_path):
    """Baseline killed at step 5 and resumed from its step-4 checkpoint (mid-epoch: 3 batches per epoch;
    Lightning runs checkpointing after the other callbacks) ends with exactly the weights of an
    uninterrupted run, and so does every later stage."""
    cfg = smoke["cfg"].copy()
    cfg.trainer.checkpoint_every_n_steps = 1
    cfg.train.baseline.optim.lr0 = 9e-3  # a key of its own: trained here from scratch, twice
    reference = train_stream(cfg, "visible", 0, ArtifactStore(tmp_path / "reference"))
    store = ArtifactStore(tmp_path / "killed")
    with pytest.raises(SimulatedKill):
        train_stream(cfg, "visible", 0, store, callbacks=[KillAt("baseline", 5)])
    partial = next((store.root / "baseline").glob("*.partial"))
    assert torch.load(partial / "last.ckpt", weights_only=True)["global_step"] == 4
    counter = CountFits()
    resumed = train_stream(cfg, "visible", 0, store, callbacks=[counter])
    assert counter.starts[0] == 4
    for stage in ("baseline", "gaussian", "evidential"):
        want = torch.load(reference[stage].path / WEIGHTS_FILE, weights_only=True)
        got = torch.load(resumed[stage].path / WEIGHTS_FILE, weights_only=True)
        assert want.keys() == got.keys()
        assert all(torch.equal(want[k], got[k]) for k in want), stage


def test_config_errors(smoke, tmp_path):
    bad = OmegaConf.to_container(smoke["cfg"])
    bad["train"]["baseline"]["bogus"] = 1
    with pytest.raises(ConfigError, match="train"):
        train_stream(bad, "infrared", 0, ArtifactStore(tmp_path))
    bad = OmegaConf.to_container(smoke["cfg"])
    bad["train"]["precision"] = "fp8"
    with pytest.raises(ConfigError, match="precision"):
        train_stream(bad, "infrared", 0, ArtifactStore(tmp_path))
    records = dict(smoke["records"], visible=smoke["test"])
    with pytest.raises(ConfigError, match="train split"):
        train_gate(smoke["cfg"], 0, records, ArtifactStore(tmp_path))
