"""The dataset a study runs on: generated when the config asks for the synthetic set, checked otherwise."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from uavfuse.data import AntiUAVDataset
from uavfuse.data.fingerprint import dataset_fingerprint
from uavfuse.data.synth import generate_dataset
from uavfuse.errors import DatasetError
from uavfuse.names import SPLITS


def ensure_dataset(cfg: DictConfig) -> Path:
    """The dataset root, generating the synthetic set first when ``dataset.generate`` (a no-op when the
    same synthetic config is already there). Real data must exist: a clear error names the root."""
    if cfg.dataset.generate:
        generate_dataset(
            cfg.dataset.synth, Path(cfg.data.root).expanduser(), num_workers=int(cfg.data.num_workers) or 1
        )
    return check_dataset(cfg)


def check_dataset(cfg: DictConfig) -> Path:
    """The dataset root ``data.root``, which must hold a usable train, val and test split (a
    DatasetError naming ``data.root`` otherwise); nothing is generated."""
    root = Path(cfg.data.root).expanduser()
    for split in SPLITS:
        try:
            AntiUAVDataset(root, split)
        except DatasetError as err:
            hint = "" if cfg.dataset.generate else "; pass data.root=<the Anti-UAV RGB-T root>"
            raise DatasetError(f"data.root={root}: no usable {split} split ({err}){hint}") from err
    return root


def dataset_kind(cfg: DictConfig) -> str:
    """``synthetic`` when the dataset root holds the synthetic generator's manifest, else ``real``."""
    return "synthetic" if dataset_fingerprint(cfg.data.root).startswith("synth:") else "real"
