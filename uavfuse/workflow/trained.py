"""A trained study's manifest, and the handle that opens one of its seeds anywhere.

Each producer writes its own parts of a seed's manifest when its phase finishes, as JSON files
``<artifacts>/manifests/<study>/seed-<seed>/<part>.json`` (a temp name, then a rename):

- ``streams``: per modality the stage artifact keys (``baseline`` → ``gaussian`` → ``evidential``) and how
  the evidential stage was trained (``precision``, ``accelerator``, ``git_sha``; ``unknown`` for a stage
  trained before its artifact kept them), and the records' keys per split;
- ``gate-<encoding>``: the gate's key and the train records it learnt from;
- ``theta-<method>-<λ>-<encoding>``: the θ_cls its evaluation calibrated on val, the artifact keys it was
  calibrated on and its MLflow run id (one evaluation job writes one such part);
- ``detect_track``: the latest detect-track study's tracker stage keys per modality, the detectors they
  stand on, and its switching thresholds calibrated on the default val split per (method, configuration).

:class:`TrainedSeed` merges the parts. Opening reads only these files and the artifact folders: no
dataset, no MLflow, no key recomputed from the asking machine's config, device or precision, so a study
whose ``artifacts/`` folder was copied to another machine opens there. A gate or θ whose inputs are not
the ``streams`` part's current records (a study retrained since) counts as missing.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavfuse.errors import ConfigError
from uavfuse.fusion.methods import Method
from uavfuse.workflow.artifacts import Artifact, ArtifactStore

MANIFESTS = "manifests"
STREAMS = "streams"
DETECT_TRACK = "detect_track"
MAIN_JOB = "make run (a sweep: its train phase)"
DETECT_TRACK_JOB = "make run EXP=detect_track"


class MissingTrainedError(ConfigError):
    """What a consumer needs of a trained study is not in its manifest (or its artifact is gone)."""


@dataclass(frozen=True)
class SeedArtifacts:
    """What evaluation of one seed consumes: records[split][modality] and the gate per encoding (a gate
    learns from beliefs under one encoding and is applied under that encoding only)."""

    records: Mapping[str, Mapping[str, Artifact]]
    gates: Mapping[str, Artifact]

    def input_keys(self, splits: Sequence[str], encoding: str, method: str) -> dict[str, str]:
        """The artifact keys an evaluation of ``method`` under ``encoding`` reads."""
        keys = {f"{s}/{m}": a.key for s in splits for m, a in self.records[s].items()}
        if method == "gated":
            keys["gate"] = self.gate(encoding).key
        return keys

    def gate(self, encoding: str) -> Artifact:
        if encoding not in self.gates:
            raise ConfigError(f"no gate trained for encoding {encoding!r} (trained: {sorted(self.gates)})")
        return self.gates[encoding]

    def seconds_per_frame(self, split: str) -> dict[str, float]:
        """Each stream's record inference wall time per frame on ``split`` (its artifact's meta)."""
        out = {}
        for modality, artifact in self.records[split].items():
            result = artifact.meta["result"]
            out[modality] = float(result["seconds"]) / max(int(result["frames"]), 1)
        return out


def manifest_dir(artifacts: str | Path, study: str, seed: int) -> Path:
    return Path(artifacts) / MANIFESTS / study / f"seed-{int(seed)}"


def theta_part(method: Method) -> str:
    return f"theta-{method.name}-{method.lam:g}-{method.encoding}"


def write_part(artifacts: str | Path, study: str, seed: int, part: str, content: Mapping[str, Any]) -> Path:
    """Write one part of ``study``'s manifest for ``seed`` whole (temp file, then rename)."""
    folder = manifest_dir(artifacts, study, seed)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{part}.json"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(content, indent=2))  # in the producer's order (stages in training order)
    os.replace(tmp, path)
    return path


def write_streams(
    artifacts: str | Path,
    study: str,
    seed: int,
    stages: Mapping[str, Mapping[str, Artifact]],
    records: Mapping[str, Mapping[str, Artifact]],
    trained: Mapping[str, Mapping[str, Any]],
) -> Path:
    """The ``streams`` part: ``stages[modality][stage]``, ``records[split][modality]`` and, per modality,
    how its stages were trained."""
    content = {
        "detectors": {m: {s: a.key for s, a in by_stage.items()} for m, by_stage in stages.items()},
        "trained": {m: dict(v) for m, v in trained.items()},
        "records": {split: {m: a.key for m, a in by_m.items()} for split, by_m in records.items()},
    }
    return write_part(artifacts, study, seed, STREAMS, content)


def write_gate(
    artifacts: str | Path, study: str, seed: int, encoding: str, gate: Artifact, train: Mapping[str, Artifact]
) -> Path:
    """The ``gate-<encoding>`` part: the gate and the train records (modality → artifact) it learnt from."""
    content = {"key": gate.key, "inputs": {m: a.key for m, a in train.items()}}
    return write_part(artifacts, study, seed, f"gate-{encoding}", content)


def write_theta(
    artifacts: str | Path,
    study: str,
    seed: int,
    method: Method,
    *,
    theta: float,
    inputs: Mapping[str, str],
    run_id: str,
) -> Path:
    """The ``theta-<method>-<λ>-<encoding>`` part: θ_cls calibrated on val from ``inputs`` (artifact keys
    as :meth:`SeedArtifacts.input_keys` names them), logged as MLflow run ``run_id``."""
    content = {"theta_cls": float(theta), "inputs": dict(inputs), "run_id": run_id}
    return write_part(artifacts, study, seed, theta_part(method), content)


def write_detect_track(
    artifacts: str | Path,
    study: str,
    seed: int,
    trackers: Mapping[str, Mapping[str, Artifact]],
    detectors: Mapping[str, Artifact],
    thresholds: Sequence[Mapping[str, Any]],
) -> Path:
    """The ``detect_track`` part: ``trackers[modality][stage]`` built on ``detectors[modality]``, and the
    switching thresholds (rows with ``method``, ``configuration`` and the threshold fields)."""
    content = {
        "trackers": {
            m: {s: [a.stage, a.key] for s, a in by_stage.items()} for m, by_stage in trackers.items()
        },
        "detectors": {m: a.key for m, a in detectors.items()},
        "thresholds": [dict(row) for row in thresholds],
    }
    return write_part(artifacts, study, seed, DETECT_TRACK, content)


@dataclass(frozen=True)
class TrainedSeed:
    """One seed of a trained study, opened from its manifest (module docs)."""

    study: str
    seed: int
    store: ArtifactStore
    parts: Mapping[str, Mapping[str, Any]]

    @classmethod
    def open(cls, artifacts: str | Path, study: str, seed: int) -> TrainedSeed:
        """The manifest of ``study``'s ``seed`` under the artifact root ``artifacts``; a
        :class:`MissingTrainedError` naming the study, the seed and the command that trains it when the
        streams were never recorded there."""
        folder = manifest_dir(artifacts, study, seed)
        parts = {}
        for path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
            try:
                parts[path.stem] = json.loads(path.read_text())
            except (OSError, ValueError) as err:
                raise ConfigError(f"{path}: not a readable manifest part ({err})") from None
        opened = cls(study, int(seed), ArtifactStore(artifacts, read_only=True), parts)
        opened._part(STREAMS, "its trained streams", MAIN_JOB)
        return opened

    def _missing(self, what: str, command: str, where: Path | None = None) -> MissingTrainedError:
        where = where or manifest_dir(self.store.root, self.study, self.seed)
        return MissingTrainedError(
            f"study {self.study}, seed {self.seed}: {what} not in {where}; {command} builds it"
        )

    def _part(self, name: str, what: str, command: str) -> Mapping[str, Any]:
        if name not in self.parts:
            raise self._missing(what, command)
        return self.parts[name]

    def _artifact(self, stage: str, key: str, what: str, command: str = MAIN_JOB) -> Artifact:
        found = self.store.find(stage, key)
        if found is None:
            raise self._missing(f"{what} (artifact {stage}/{key})", command, self.store.root)
        return found

    @property
    def modalities(self) -> tuple[str, ...]:
        return tuple(self.parts[STREAMS]["detectors"])

    def stages(self, modality: str) -> dict[str, Artifact]:
        """``modality``'s stage artifacts in training order (the last is the evidential detector)."""
        detectors = self.parts[STREAMS]["detectors"]
        if modality not in detectors:
            raise self._missing(f"a {modality} detector", MAIN_JOB)
        return {s: self._artifact(s, k, f"the {modality} {s} stage") for s, k in detectors[modality].items()}

    def detector(self, modality: str) -> Artifact:
        """``modality``'s evidential-stage detector (weights and architecture in its folder)."""
        return self.stages(modality)["evidential"]

    def trained(self, modality: str) -> Mapping[str, Any]:
        """How ``modality``'s evidential stage was trained: ``precision``, ``accelerator``, ``git_sha``."""
        return self.parts[STREAMS]["trained"][modality]

    def records(self, split: str, modality: str) -> Artifact:
        keys = self.parts[STREAMS]["records"]
        if modality not in keys.get(split, {}):
            raise self._missing(f"the {modality} records of {split}", MAIN_JOB)
        return self._artifact("records", keys[split][modality], f"the {modality} records of {split}")

    def gate(self, encoding: str) -> Artifact:
        """The gate trained on this seed's train records under ``encoding``."""
        part = self.parts.get(f"gate-{encoding}")
        if part is None or part["inputs"] != self.parts[STREAMS]["records"]["train"]:
            raise self._missing(f"a gate for encoding {encoding} trained on its records", MAIN_JOB)
        return self._artifact("gate", part["key"], f"the {encoding} gate")

    def seed_artifacts(self, gate_encodings: Sequence[str] = ()) -> SeedArtifacts:
        """The records of every split and the gates of ``gate_encodings`` (what an evaluation reads)."""
        keys = self.parts[STREAMS]["records"]
        records = {split: {m: self.records(split, m) for m in keys[split]} for split in keys}
        return SeedArtifacts(records, {e: self.gate(e) for e in gate_encodings})

    def theta(self, method: Method) -> tuple[float, str]:
        """The θ_cls the study's evaluation of ``method`` calibrated on val from this seed's current
        records, and its MLflow run id."""
        part = self.parts.get(theta_part(method))
        records = self.parts[STREAMS]["records"]
        current = {f"{s}/{m}": k for s, by_modality in records.items() for m, k in by_modality.items()}
        current["gate"] = self.parts.get(f"gate-{method.encoding}", {}).get("key")
        if part is None or part["inputs"] != {k: current.get(k) for k in part["inputs"]}:
            raise self._missing(
                f"a θ_cls calibrated on val for method {method.name}, λ {method.lam:g}, encoding "
                f"{method.encoding} on its current records",
                f"{MAIN_JOB} with eval.theta_cls=auto",
            )
        return float(part["theta_cls"]), str(part["run_id"])

    def _detect_track(self) -> Mapping[str, Any]:
        part = self._part(DETECT_TRACK, "the detect-track study's trackers", DETECT_TRACK_JOB)
        if any(
            self.parts[STREAMS]["detectors"].get(m, {}).get("evidential") != k
            for m, k in part["detectors"].items()
        ):
            raise self._missing("trackers built on its current detectors", DETECT_TRACK_JOB)
        return part

    def trackers(self, modality: str) -> dict[str, Artifact]:
        """``modality``'s tracker stages (``siamcar`` → ``gaussian`` → ``evidential`` → ``verify``)."""
        by_stage = self._detect_track()["trackers"].get(modality)
        if by_stage is None:
            raise self._missing(f"a {modality} tracker", DETECT_TRACK_JOB)
        what = f"the {modality} tracker's {{}} stage"
        return {s: self._artifact(*ref, what.format(s), DETECT_TRACK_JOB) for s, ref in by_stage.items()}

    def thresholds(self, method: str, configuration: str) -> dict[str, float]:
        """The switching thresholds of ``method`` under ``configuration`` (calibrated on default val)."""
        for row in self._detect_track()["thresholds"]:
            if row["method"] == method and row["configuration"] == configuration:
                return {k: float(v) for k, v in row.items() if k not in ("method", "configuration")}
        raise self._missing(f"switching thresholds for {method} under {configuration}", DETECT_TRACK_JOB)
