"""Load an official YOLOv5 v7.0 ``state_dict`` (or one of ours) into :class:`~uavfuse.detector.model.YOLOv5`.

Expected file: a plain state_dict saved with ``torch.save(ckpt['model'].float().state_dict(), path)`` from an
official checkpoint (an official ``.pt`` pickles whole modules and cannot be read with
``weights_only=True``), or a dict holding one under ``"model"`` or ``"state_dict"``. Key names are the
reference's (``model.0.conv.weight`` … ``model.24.anchors``), which ours share.

Rules (every key is accounted for in the returned :class:`LoadReport`):
- shared keys must match in shape and are loaded — except Detect ``model.24.m.*``: a shape mismatch there
  (different ``num_classes``, anchors per level or level channels) skips that whole conv (weight and
  bias) with a warning and it keeps its initialisation (the usual transfer from COCO's 80 classes);
- ``model.24.anchors`` (grid units) is loaded only with ``load_anchors=True`` (then skipped with a warning
  on a shape mismatch); by default the model keeps its own anchors, as the reference's train.py does when
  anchors are configured, so refit anchors survive a transfer from COCO weights;
- file keys of layers that are ``nn.Identity`` placeholders in the model, or of Detect levels the model
  does not have (``model.24.m.<i>``, i ≥ L), are ignored (reported); any other unknown key is an error.
  Detect convs are matched by index, so levels (3, 4) take the file's P3/P4 convs, while e.g. levels
  (4, 5) from a 3-level file get theirs skipped by the shape rule (channels differ per level);
- model keys absent from the file are allowed only for the new heads (``model.24.var.*``, ``model.24.evi.*``)
  and are reported as missing; any other absent key is an error.
Errors raise :class:`~uavfuse.errors.ConfigError` naming the file and the offending keys.
"""

from __future__ import annotations

import pickle
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from uavfuse.detector.model import DETECT_INDEX, YOLOv5
from uavfuse.errors import ConfigError

_ANCHORS_KEY = f"model.{DETECT_INDEX}.anchors"
_DETECT_CONV = re.compile(rf"model\.{DETECT_INDEX}\.m\.(\d+)\.")
_HEAD_PREFIXES = (f"model.{DETECT_INDEX}.var.", f"model.{DETECT_INDEX}.evi.")
_LAYER = re.compile(r"model\.(\d+)\.")
_SHOW = 8


@dataclass(frozen=True)
class LoadReport:
    """What :func:`load_yolov5_state_dict` did with every key (sorted tuples of key names)."""

    path: Path
    loaded: tuple[str, ...]
    skipped: tuple[str, ...]
    missing: tuple[str, ...]
    ignored: tuple[str, ...]


def _read_state_dict(path: Path) -> dict[str, Tensor]:
    if not path.is_file():
        raise ConfigError(f"{path}: checkpoint file not found")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as e:
        raise ConfigError(
            f"{path}: not a weights-only state_dict ({type(e).__name__}: {str(e).splitlines()[0]}); "
            "export one with torch.save(ckpt['model'].float().state_dict(), path)"
        ) from e
    if isinstance(obj, Mapping):
        for key in ("model", "state_dict"):
            if isinstance(obj.get(key), Mapping):
                obj = obj[key]
                break
    if (
        not isinstance(obj, Mapping)
        or not obj
        or not all(isinstance(k, str) and isinstance(v, Tensor) for k, v in obj.items())
    ):
        raise ConfigError(
            f"{path}: expected a state_dict (str → Tensor), or a dict with one under 'model'/'state_dict'"
        )
    return dict(obj)


def _fmt(keys: list[str]) -> str:
    more = f" … (+{len(keys) - _SHOW} more)" if len(keys) > _SHOW else ""
    return ", ".join(keys[:_SHOW]) + more


def load_yolov5_state_dict(model: YOLOv5, path: str | Path, *, load_anchors: bool = False) -> LoadReport:
    """Load the state_dict file at ``path`` into ``model`` in place under the module docstring's rules."""
    path = Path(path)
    theirs = _read_state_dict(path)
    ours = model.state_dict()
    placeholders = {i for i, layer in enumerate(model.model) if isinstance(layer, nn.Identity)}

    load: dict[str, Tensor] = {}
    skipped, ignored, mismatched, unexpected = [], [], [], []
    for key, value in theirs.items():
        if key not in ours:
            layer = _LAYER.match(key)
            conv = _DETECT_CONV.match(key)
            if (layer and int(layer.group(1)) in placeholders) or (
                conv and int(conv.group(1)) >= len(model.levels)
            ):
                ignored.append(key)
            else:
                unexpected.append(key)
        elif key == _ANCHORS_KEY and not load_anchors:
            skipped.append(key)
        elif value.shape == ours[key].shape:
            load[key] = value
        elif key == _ANCHORS_KEY or _DETECT_CONV.match(key):
            skipped.append(key)
        else:
            mismatched.append(f"{key} {tuple(value.shape)} vs model {tuple(ours[key].shape)}")
    # a Detect conv is loaded whole or not at all (never a bias without its weight)
    partial = {m.group(0) for k in skipped if (m := _DETECT_CONV.match(k))}
    for key in [k for k in load if k.startswith(tuple(partial))]:
        skipped.append(key)
        del load[key]
    absent = [k for k in ours if k not in theirs]
    missing = [k for k in absent if k.startswith(_HEAD_PREFIXES)]
    lacking = [k for k in absent if not k.startswith(_HEAD_PREFIXES)]

    problems = []
    if mismatched:
        problems.append(f"shape mismatch (wrong variant?): {_fmt(mismatched)}")
    if unexpected:
        problems.append(f"keys unknown to the model: {_fmt(unexpected)}")
    if lacking:
        problems.append(f"model keys missing from the file: {_fmt(lacking)}")
    if problems:
        c = model.config
        arch = f"YOLOv5(depth={c['depth_multiple']}, width={c['width_multiple']}, levels={model.levels})"
        raise ConfigError(f"{path}: cannot load into {arch}: " + "; ".join(problems))

    shape_skipped = [k for k in skipped if k != _ANCHORS_KEY or load_anchors]
    if shape_skipped:
        warnings.warn(
            f"{path}: skipped Detect tensors with a different shape (num_classes / anchors / levels), "
            f"they keep their initialisation: {_fmt(shape_skipped)}",
            stacklevel=2,
        )
    model.load_state_dict(load, strict=False)
    return LoadReport(
        path, tuple(sorted(load)), tuple(sorted(skipped)), tuple(sorted(missing)), tuple(sorted(ignored))
    )
