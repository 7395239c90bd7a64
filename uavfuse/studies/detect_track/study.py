"""The detect-track study (``task: detect_track``, ``make run EXP=detect_track``): the study's appendix
system, and the experiment that separates its two explanations for detect-track not helping.

Steps, per seed (and per seed and data set for 3.; ``detect_track.workers`` processes side by side):

1. the main job's detectors, clean records and θ_cls, read-only (a missing one says to run the main job);
2. per stream: the ``reappearance`` data's records (the main job's detector on the synthetic preset with
   long occlusions, generated once under ``paths.data``) and the four tracker stages
   (:mod:`uavfuse.studies.detect_track.trackers`), all content-addressed artifacts;
3. per data set, everything calibrated on that data set's own val split: ``detect`` = the evaluation's
   decisions at the method's θ_cls (calibrated as the main job does); per tracking configuration
   (``detect_track_peak``: the tracker's opinion at the score map's peak, the study's;
   ``detect_track_verify``: the verification head's) the switching thresholds
   (:func:`uavfuse.studies.detect_track.evaluate.calibrated_thresholds`, with the number of started and
   kept frames they come from in ``thresholds.csv``), the test split scored
   (:mod:`uavfuse.studies.detect_track.evaluate`), and ``detect_gates_<peak|verify>``: detection only
   under that configuration's DETECT-branch thresholds (tracking off), so tracking and gating are
   separate contrasts;
4. seed 0, default data, DBF, ``detect_track_peak`` (the study's): the sensitivity of val Acc to each
   calibrated threshold moved by ±25 % of itself.

The report (:mod:`uavfuse.studies.detect_track.report`) goes to ``detect_track.out`` through a temporary
folder and is logged as a ``kind=detect_track`` MLflow run under the study's parent. Methods are fused at λ =
1 under the vacuous encoding (the study's setting).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from uavfuse.config import stream_cfg
from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.synth import generate_dataset
from uavfuse.data.synth.config import as_synth_config
from uavfuse.detector.device import resolve_device
from uavfuse.errors import ConfigError
from uavfuse.evaluation.scoring import acc_per_sequence, calibrated_thetas, score_candidates, split_metrics
from uavfuse.evaluation.statistics import stats_config
from uavfuse.fusion.methods import (
    BELIEF_FUSION,
    FUSION_ORDER,
    STREAM_METHODS,
    Method,
    MethodOutput,
    apply_method,
)
from uavfuse.names import EVAL_SPLITS
from uavfuse.records.paired import PairedFrames, pair_records
from uavfuse.records.schema import read_records
from uavfuse.report.layout import DISPLAY
from uavfuse.report.render import write_table
from uavfuse.studies.base import FolderStudy
from uavfuse.studies.detect_track import report
from uavfuse.studies.detect_track.differences import SEQUENCE_COLUMNS, differences, sequence_rows
from uavfuse.studies.detect_track.evaluate import (
    REPORTED,
    SUCCESS_IOU,
    Run,
    calibrated_thresholds,
    calibration_frames,
    detect_gated,
    permissive,
    run_acc_per_sequence,
    run_metrics,
    run_split,
)
from uavfuse.studies.detect_track.trackers import (
    TRACKER_STAGES,
    check_architecture,
    stage_config,
    train_trackers,
)
from uavfuse.switching.switcher import sensitivity_grid
from uavfuse.tracker.runtime import VERIFICATION_STAGE
from uavfuse.workflow.artifacts import Artifact, ArtifactStore
from uavfuse.workflow.inference import infer_stream
from uavfuse.workflow.networks import load_tracker
from uavfuse.workflow.settings import parse_settings
from uavfuse.workflow.trained import TrainedSeed, write_detect_track

CONFIG_STAGE = {f"detect_track_{v}": stage for v, stage in VERIFICATION_STAGE.items()}
TRACKING = tuple(CONFIG_STAGE)
SENSITIVITY_CONFIGURATION = "detect_track_peak"  # the study's own
GATED = {"detect_track_peak": "detect_gates_peak", "detect_track_verify": "detect_gates_verify"}


def _main_job(cfg: DictConfig, seed: int) -> tuple[dict[str, Artifact], dict[str, dict[str, Artifact]]]:
    """``seed``'s detectors and records of the main job, opened from the study's manifest."""
    trained = TrainedSeed.open(cfg.paths.artifacts, cfg.study, seed)
    return {m: trained.detector(m) for m in FUSION_ORDER}, trained.seed_artifacts().records


def _data_cfg(cfg: DictConfig, modality: str, root: Path) -> DictConfig:
    scfg = stream_cfg(cfg, modality)
    scfg.data.root = str(root)
    return scfg


def _stream_task(cfg: dict, seed: int, modality: str, root: str) -> dict[str, Any]:
    """One stream of one seed (a worker): the reappearance records and the tracker stages."""
    cfg = OmegaConf.create(cfg)
    store = ArtifactStore(cfg.paths.artifacts)
    weights, _ = _main_job(cfg, seed)
    records = {
        split: infer_stream(
            _data_cfg(cfg, modality, Path(root)), modality, split, weights[modality], store, progress=False
        )
        for split in EVAL_SPLITS
    }
    trackers = train_trackers(cfg, modality, seed, weights[modality], store)
    return {"records": records, "trackers": trackers}


def _paired(records: dict[str, dict[str, Artifact]]) -> dict[str, PairedFrames]:
    return {s: pair_records({m: read_records(a.path) for m, a in records[s].items()}) for s in EVAL_SPLITS}


def _detection_rows(
    test: PairedFrames,
    configuration: str,
    out: MethodOutput,
    theta: float,
    variant: str,
    seed: int,
    data: str,
) -> tuple[list[dict], list[dict]]:
    """A detection-only configuration's test metric rows (no tracking: TRACK share and switches 0) and its
    per-sequence Acc rows."""
    scored = score_candidates(out, test)
    metrics = split_metrics(out, scored, test, theta, variant)
    values = {"acc": metrics["acc"], "miou": metrics["miou"], "track_share": 0.0, "switches_per_100": 0.0}
    rows = [
        {"configuration": configuration, "method": out.method, "metric": k, "value": v}
        for k, v in values.items()
    ]
    acc = acc_per_sequence(out, scored, test, theta, variant)
    return rows, sequence_rows(acc, test.sequences, seed, data, configuration, out.method)


def _samples(frames) -> dict[str, np.ndarray]:
    out = frames.output
    return {
        "track": frames.track,
        "success": frames.scored.iou >= SUCCESS_IOU,
        "has_box": out.has_box,
        "b_uav": out.belief[:, 0],
        "sigma2": out.sigma2,
        "u": out.uncertainty,
    }


def _evaluation_task(
    cfg: dict, seed: int, data: str, roots: dict[str, str], streams: dict[str, dict]
) -> dict:
    """Every method and configuration of one seed on one data set (a worker): rows, thresholds, and for
    the first seed on the default data the histogram samples and the sensitivity table."""
    cfg = OmegaConf.create(cfg)
    dt = cfg.detect_track
    variant = str(cfg.eval.acc_variant)
    weights, main_records = _main_job(cfg, seed)
    methods = [Method(name) for name in dt.methods]  # λ = 1, vacuous: the study's setting
    tracking = [c for c in dt.configurations if c in TRACKING]
    if data == "default":
        paired = _paired(main_records)
    else:
        paired = _paired({s: {m: streams[m]["records"][s] for m in FUSION_ORDER} for s in EVAL_SPLITS})
    thetas = calibrated_thetas(paired["val"], methods, {}, variant)  # on the val split of the data tested
    nets = {
        c: {m: load_tracker(streams[m]["trackers"][CONFIG_STAGE[c]], weights[m]) for m in FUSION_ORDER}
        for c in tracking
    }
    first = seed == int(cfg.seeds[0]) and data == "default"
    datasets = {s: AntiUAVDataset(Path(roots[data]), s) for s in EVAL_SPLITS}
    device = resolve_device(cfg.trainer.accelerator)
    rows, sequences = [], []
    if "detect" in dt.configurations:
        for method, theta in thetas.items():
            out = apply_method(method, paired["test"])
            got = _detection_rows(paired["test"], "detect", out, theta, variant, seed, data)
            rows, sequences = rows + got[0], sequences + got[1]
    start = [Run(m, c, permissive(thetas[m])) for m in methods for c in tracking]
    calibration = run_split(datasets["val"], paired["val"], start, nets, device=device)
    runs, thresholds, samples = [], [], {}
    for run in start:
        calibrated = calibrated_thresholds(calibration[run], run.thresholds)
        runs.append(Run(run.method, run.configuration, calibrated))
        started, maintained = calibration_frames(calibration[run])
        thresholds.append(
            {"seed": seed, "data": data, "method": run.method.name, "configuration": run.configuration}
            | dataclasses.asdict(calibrated)
            | {"n_started": int(started.sum()), "n_maintained": int(maintained.sum())}
        )
        gated = detect_gated(paired["test"], run.method, calibrated)
        got = _detection_rows(paired["test"], GATED[run.configuration], gated, REPORTED, variant, seed, data)
        rows, sequences = rows + got[0], sequences + got[1]
        if first:
            samples[(run.configuration, run.method.name)] = _samples(calibration[run])
    tested = run_split(datasets["test"], paired["test"], runs, nets, device=device)
    for run in runs:
        metrics = run_metrics(tested[run], paired["test"], variant)
        rows += [
            {"configuration": run.configuration, "method": run.method.name, "metric": k, "value": v}
            for k, v in metrics.items()
        ]
        acc = run_acc_per_sequence(tested[run], paired["test"], variant)
        sequences += sequence_rows(
            acc, paired["test"].sequences, seed, data, run.configuration, run.method.name
        )
    sensitivity = []
    if first and "dbf" in dt.methods:
        grid = [
            (run.configuration, name, offset, t)
            for run in runs
            if run.method.name == "dbf" and run.configuration == SENSITIVITY_CONFIGURATION
            for name, offset, t in sensitivity_grid(run.thresholds)
        ]
        probe = [Run(Method("dbf"), c, t) for c, _, _, t in grid]
        probed = run_split(datasets["val"], paired["val"], list(dict.fromkeys(probe)), nets, device=device)
        for (config, name, offset, t), run in zip(grid, probe, strict=True):
            sensitivity.append(
                {
                    "configuration": config,
                    "threshold": name,
                    "offset": offset,
                    "value": getattr(t, name) if name != "all" else np.nan,
                    "val_acc": run_metrics(probed[run], paired["val"], variant)["acc"],
                }
            )
    return {
        "rows": [{**r, "seed": seed, "data": data, "split": "test"} for r in rows],
        "sequences": sequences,
        "thresholds": thresholds,
        "samples": samples,
        "sensitivity": sensitivity,
    }


def _data_roots(cfg: DictConfig) -> dict[str, str]:
    roots = {"default": str(Path(cfg.data.root).expanduser())}
    dt = cfg.detect_track
    if "reappearance" in dt.data:
        synth = as_synth_config(dt.reappearance)
        root = Path(cfg.paths.data).expanduser() / "synth" / synth.name
        generate_dataset(synth, root, num_workers=int(cfg.data.num_workers) or 1)
        roots["reappearance"] = str(root)
    unknown = sorted(set(dt.data) - set(roots))
    if unknown:
        raise ConfigError(f"detect_track.data: unknown data sets {unknown}; known: default, reappearance")
    return roots


@dataclass(frozen=True)
class Evaluated:
    """Every worker's result (rows, thresholds, samples, sensitivity), the metric rows, the per-sequence
    Acc and the contrasts with their families, the streams' trackers per seed, the report's ``about``."""

    results: list[dict]
    rows: pd.DataFrame
    per_sequence: pd.DataFrame
    differences: pd.DataFrame
    families: dict
    streams: dict[int, dict[str, dict]]
    about: dict[str, str]


class DetectTrackStudy(FolderStudy):
    """The detect-track study (module docs)."""

    name = "detect_track"
    title = "detect-track"

    def check(self) -> None:
        """The config, the dataset and every seed's trained detectors (opened read-only)."""
        super().check()
        dt = self.cfg.detect_track
        if int(parse_settings(self.cfg).data.frame_stride) != 1:
            raise ConfigError("detect_track needs every frame's record: data.frame_stride must be 1")
        unknown = sorted(set(dt.methods) - set(STREAM_METHODS) - set(BELIEF_FUSION))
        if unknown:
            raise ConfigError(
                f"detect_track.methods: {unknown} cannot run detect-track here (known: ir, rgb, "
                f"{', '.join(BELIEF_FUSION)}; 'gated' needs its trained gate, which detect-track does not "
                "load, and 'dms' has no fused opinion)"
            )
        check_architecture(dt)
        self.seeds = [int(s) for s in self.cfg.seeds]
        self.detectors = {seed: _main_job(self.cfg, seed)[0] for seed in self.seeds}  # fail before any work

    def build(self) -> dict[int, dict[str, dict]]:
        """Per seed and stream the reappearance records and the tracker stages."""
        cfg, dt = self.cfg, self.cfg.detect_track
        self.roots = _data_roots(cfg)
        self.resolved = OmegaConf.to_container(cfg, resolve=True)
        steps = sum(stage_config(dt, stage).total_steps for stage in TRACKER_STAGES)
        self.say(
            "plan",
            f"{len(self.seeds)} seeds x {len(dt.methods)} methods x {list(dt.configurations)} on "
            f"{list(dt.data)}; trackers ({dt.backbone}): {steps} steps per stream",
        )
        data = self.roots.get("reappearance", self.roots["default"])
        tasks = [(self.resolved, seed, m, data) for seed in self.seeds for m in FUSION_ORDER]
        built = self.in_workers("streams", _stream_task, tasks, int(dt.workers), "streams")
        streams = {seed: {} for seed in self.seeds}
        for (_, seed, m, _), result in zip(tasks, built, strict=True):
            streams[seed][m] = result
        return streams

    def evaluate(self, streams: dict[int, dict[str, dict]]) -> Evaluated:
        dt = self.cfg.detect_track
        jobs = [
            (self.resolved, seed, data, self.roots, streams[seed]) for seed in self.seeds for data in dt.data
        ]
        results = self.in_workers("evaluate", _evaluation_task, jobs, int(dt.workers), "(seed, data) pairs")
        about = {
            "data": ", ".join(f"{k} ({v})" for k, v in self.roots.items()),
            "seeds": ", ".join(map(str, self.seeds)),
            "fusion": "λ = 1, vacuous encoding; detect: the main job's gate, θ_cls calibrated on the val "
            "split of the data set tested",
            "thresholds": "calibrated per seed, data set, method and configuration on that data set's val "
            "(95th percentiles); detect_gates_*: detection only under those DETECT-branch thresholds",
        }
        rows = pd.DataFrame([r for res in results for r in res["rows"]])
        per_sequence = pd.DataFrame(
            [r for res in results for r in res["sequences"]], columns=SEQUENCE_COLUMNS
        )
        with self.phase("statistics"):
            table, families = differences(per_sequence, list(dt.methods), stats_config(self.cfg.stats))
        return Evaluated(results, rows, per_sequence, table, families, streams, about)

    def write(self, evaluated: Evaluated, folder: Path) -> None:
        """The report, and per seed what ``uavfuse detect tracking=`` opens (the trackers and the
        thresholds calibrated on default val) in the study's manifest."""
        results = evaluated.results
        write_table(report.detect_track_table(report.tidy_rows(evaluated.rows)), folder / "tables")
        thresholds = pd.DataFrame([t for res in results for t in res["thresholds"]])
        thresholds.to_csv(folder / "tables" / "thresholds.csv", index=False)
        pd.DataFrame([s for res in results for s in res["sensitivity"]]).to_csv(
            folder / "tables" / "sensitivity.csv", index=False
        )
        samples_of = next((res["samples"] for res in results if res["samples"]), {})
        for (config, method), samples in samples_of.items():
            title = (
                f"{config}, {DISPLAY.get(method, method)}: switching signals on val (seed {self.seeds[0]})"
            )
            report.histogram_figure(samples, title, folder / "figures" / f"signals_{config}_{method}.png")
        evaluated.differences.to_csv(folder / "tables" / "differences.csv", index=False)
        evaluated.per_sequence.to_csv(folder / "per_sequence.csv", index=False)
        stats = stats_config(self.cfg.stats)
        text = report.findings(evaluated.differences, evaluated.families, stats, evaluated.about, thresholds)
        (folder / "findings.md").write_text(text, encoding="utf-8")
        for seed in self.seeds:
            calibrated = [
                {k: v for k, v in t.items() if k not in ("seed", "data", "n_started", "n_maintained")}
                for res in results
                for t in res["thresholds"]
                if t["seed"] == seed and t["data"] == "default"
            ]
            trackers = {m: evaluated.streams[seed][m]["trackers"] for m in FUSION_ORDER}
            write_detect_track(
                self.cfg.paths.artifacts, self.cfg.study, seed, trackers, self.detectors[seed], calibrated
            )
