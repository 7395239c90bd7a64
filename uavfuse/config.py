"""The root structured config of every study command, registered in Hydra's ConfigStore as ``study_schema``.

Every key a study reads is declared here, with its one default: ``conf/config.yaml`` puts this schema
first in its defaults list, so composition runs in struct mode and a key that is not declared — a typo
in an experiment file or on the command line — fails with Hydra's "not in struct" error. The YAML
files only select a group option (``model=tiny``, ``train=demo``, …) or override a value; the defaults
of code built from a plain mapping (``StreamDataModule(dict(root=...))``, ``parse_settings``) are these
same dataclasses. Groups: ``data`` (:class:`~uavfuse.data.stream_config.StreamDataConfig`), ``model``,
``train``, ``trainer``, ``logger``, ``eval``, ``dataset`` (with ``synth``), ``bench``, ``report``,
``stats`` (:class:`~uavfuse.evaluation.statistics.StatsConfig`), ``plan``, ``degrade``, ``robustness``,
``detect_track``, ``paths``; root keys ``task``, ``study``, ``seeds``,
``modalities``, ``stream_workers``, ``img_size``, ``stream_overrides``, ``phase``.

Struct mode cannot check the keys of a mapping-typed value, which an experiment file may extend freely:
:func:`check_study_config`, run on the composed config before any work, checks those (``modalities``,
``img_size``, ``stream_overrides``, ``degrade.corruptions``, the ``stats`` values, the synthetic configs'
``attributes.tc_contrast``). ``logger.tags`` is free-form by design. Reading a composed study config:
:func:`stream_cfg` (the config one stream sees), :func:`stream_group` (one group of it),
:func:`group_config` (a group as its dataclass) and :func:`eval_config` (the checked ``eval`` group).

Nothing here imports Lightning or MLflow (every schema is a plain dataclass), so ``uavfuse detect``
composes a study without loading the training framework.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from uavfuse.data.stream_config import StreamDataConfig
from uavfuse.data.synth.config import SynthConfig, as_synth_config, validate_config
from uavfuse.data.synth.config import register_configs as register_synth_configs
from uavfuse.degrade import SCOPES
from uavfuse.detector.precision import check_precision
from uavfuse.errors import ConfigError
from uavfuse.evaluation.scoring import check_acc_variant, check_theta
from uavfuse.evaluation.statistics import StatsConfig, stats_config
from uavfuse.evidential import ENCODINGS
from uavfuse.fusion.methods import METHODS
from uavfuse.names import MODALITIES
from uavfuse.stages.configs import (
    DetectorStageConfig,
    EvidentialConfig,
    GateConfig,
    GaussianConfig,
    TrackerStageConfig,
    tracker_optim,
)

SCHEMA_NAME = "study_schema"


@dataclass
class ModelConfig:
    """Detector architecture (``conf/model``). ``anchors``: "default", "auto" or pixels [L][A][2]."""

    name: str = "yolov5s"
    depth_multiple: float = 0.33
    width_multiple: float = 0.50
    num_classes: int = 1
    levels: list[int] = field(default_factory=lambda: [3, 4, 5])
    anchors: Any = "default"
    anchors_per_level: int = 3
    evidence_activation: str = "relu"
    init_from: str | None = None
    conf_thres: float = 0.25


@dataclass
class TrainConfig:
    """Training recipe of every stage (``conf/train``), by default the study's (DESIGN.md §3; the
    baseline accumulates 4 batches of 16, YOLOv5's nominal batch 64); ``precision`` is Lightning's
    (:data:`~uavfuse.detector.precision.PRECISIONS`) or ``auto``, decided at runtime: mixed precision on
    a GPU (bf16 where supported, else fp16, as the reference YOLOv5 trains with AMP), on a CPU bf16 only
    where AMX makes it faster (:mod:`uavfuse.detector.precision`); the heads and losses stay fp32."""

    precision: str = "auto"
    baseline: DetectorStageConfig = field(default_factory=lambda: DetectorStageConfig(accumulate=4))
    gaussian: GaussianConfig = field(default_factory=GaussianConfig)
    evidential: EvidentialConfig = field(default_factory=EvidentialConfig)
    gate: GateConfig = field(default_factory=GateConfig)

    def __post_init__(self) -> None:
        check_precision(self.precision)


@dataclass
class TrainerConfig:
    """Hardware and bookkeeping (``conf/trainer``); none of it enters an artifact key. ``accelerator``
    cpu | gpu | auto (Lightning's, and the device of inference and the bench); ``strategy`` Lightning's
    (auto | ddp | …; ``ddp`` on one device runs the distributed code path in one process);
    ``checkpoint_every_n_steps`` the last.ckpt cadence a killed stage resumes from; ``profiler``
    Lightning's (None | simple | advanced); ``infer_batch_size`` frames per batch of record inference;
    ``progress_bar`` Lightning's bar, shown only in a single interactive process (False: never; each stage
    prints its plain progress lines anyway)."""

    accelerator: str = "cpu"
    devices: int = 1
    strategy: str = "auto"
    progress_bar: bool = True
    log_every_n_steps: int = 10
    checkpoint_every_n_steps: int = 200
    profiler: str | None = None
    infer_batch_size: int = 32


@dataclass
class LoggerConfig:
    """MLflow (the ``logger`` group). ``tracking_uri`` None = ``sqlite:///<cwd>/mlflow.db``; ``tags`` go on
    every run (e.g. git sha, study); ``enabled`` False trains without a logger."""

    enabled: bool = True
    tracking_uri: str | None = None
    experiment_name: str = "uavfuse"
    tags: dict[str, str] = field(default_factory=dict)


@dataclass
class EvalConfig:
    """Which evaluations a study runs (the ``eval`` group): every method, λ = 1 and the study's encoding
    by default. ``lambdas`` apply to dbf/dbf_doc only (the other methods do not depend on λ and run
    once, tagged λ = ``default_lambda``); ``encodings`` vacuous | objectness; ``theta_cls`` is ``auto``
    (calibrated on val over {0.05, …, 0.95}, applied unchanged on test) or a number in (0, 1];
    ``acc_variant`` one of antiuav, edtc, sa."""

    methods: list[str] = field(default_factory=lambda: list(METHODS))
    lambdas: list[float] = field(default_factory=lambda: [1.0])
    default_lambda: float = 1.0
    encodings: list[str] = field(default_factory=lambda: ["vacuous"])
    theta_cls: Any = "auto"
    acc_variant: str = "antiuav"


@dataclass
class DatasetConfig:
    """Where the study's data comes from: ``generate`` the synthetic set (``synth``) when ``data.root``
    holds no dataset (it is a no-op when the same synthetic config is there); False = real data only."""

    generate: bool = True
    synth: SynthConfig = field(default_factory=SynthConfig)


@dataclass
class BenchConfig:
    """The efficiency run of the main job (``uavfuse.bench``): on or off, the split whose frames it
    decodes, the throughput batch, untimed warm-up and timed repeats per method and mode."""

    enabled: bool = True
    split: str = "test"
    batch_size: int = 8
    warmup: int = 3
    repeats: int = 10


@dataclass
class ReportConfig:
    """Whether the main job and a sweep end by writing ``reports/<study>/``."""

    enabled: bool = True


@dataclass
class PlanConfig:
    """The dry run of a sweep (``uavfuse plan``, ``make sweep DRY=1``; ``uavfuse.workflow.plan``):
    ``images_per_s`` the training throughput its GPU-hours divide by (one figure for every stage; None:
    measured here, ``measure_steps`` timed training steps per stage phase and stream, of
    ``measure_batch`` images on the CPU and of the stage's own batch on a GPU); ``train_pins`` the
    overrides phase 1 of ``make sweep`` adds to pin the evaluation axes (the Makefile passes its own)."""

    images_per_s: float | None = None
    measure_batch: int = 2
    measure_steps: int = 2
    train_pins: list[str] = field(default_factory=list)


@dataclass
class DegradeConfig:
    """The corruptions a robustness study evaluates under (``conf/degrade``, composable per modality:
    ``degrade=[visible,infrared]``; ``uavfuse.degrade``): ``corruptions`` maps a scope (``visible``,
    ``infrared``, ``both``) to corruption names, each evaluated at every one of ``severities`` (1–4;
    severity 0, the clean frames, is always evaluated)."""

    corruptions: dict[str, list[str]] = field(default_factory=dict)
    severities: list[int] = field(default_factory=lambda: [1, 2, 3, 4])


@dataclass
class ViewConfig:
    """An extra view for N-view fusion: the stream ``name`` is ``modality``'s detector shown its frames
    under ``corruption`` (``scope/name``) at ``severity``."""

    name: str = "visible_haze"
    modality: str = "visible"
    corruption: str = "visible/haze"
    severity: int = 2


@dataclass
class RobustnessConfig:
    """The robustness study (``task: robustness``, ``make run EXP=robustness``;
    ``uavfuse.studies.robustness``): the study's trained detectors under every corruption of ``degrade`` on
    ``split``, every ``frame_stride``-th record frame, each method × ``encodings`` (× ``lambdas`` for DBF /
    DBF-doc), θ_cls calibrated on clean val and, as a second arm, on the val split under the same condition
    (every ``val_frame_stride``-th val record frame, the frames the N-view section calibrates on too);
    ``extra_view`` and ``view_methods`` its N-view section;
    ``workers`` processes run the corrupted streams' inference side by side; the report goes to ``out``.
    ``frame_stride`` 5 reads 509 paired frames per condition and seed on the demo's 60 test sequences (at
    least 452: one flipped frame moves Acc by 0.002); ``val_frame_stride`` 12 reads 48 (val Acc is flat in
    θ_cls, so the calibration needs no more)."""

    split: str = "test"
    frame_stride: int = 5
    val_frame_stride: int = 12
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    encodings: list[str] = field(default_factory=lambda: ["vacuous", "objectness"])
    lambdas: list[float] = field(default_factory=lambda: [0.25, 1.0, 4.0])
    extra_view: ViewConfig = field(default_factory=ViewConfig)
    view_methods: list[str] = field(default_factory=lambda: ["abf", "dbf_doc"])
    workers: int = 2
    out: str = "${paths.reports}/robustness"


def _tracker_stage(phase: str, max_steps: int, lr0: float, optimizer: str = "sgd_classic") -> Any:
    return field(
        default_factory=lambda: TrackerStageConfig(
            phase=phase, max_steps=max_steps, optim=tracker_optim(lr0, optimizer)
        )
    )


@dataclass
class DetectTrackConfig:
    """The detect-track study (``task: detect_track``, ``make run EXP=detect_track``;
    ``uavfuse.studies.detect_track``): per seed and stream a tracker on the main job's detector backbone,
    trained in the stages ``siamcar`` → ``gaussian`` → ``evidential`` → ``verify`` (``TrackerStageConfig``) on
    template/search pairs of the train split (``pairs_gap`` frames apart, the search crop moved by up to
    ``pairs_shift`` of its side and scaled by up to ``exp(±pairs_scale)``); ``methods`` × ``configurations``
    evaluated on ``data`` (``default``: the study's dataset; ``reappearance``: the synthetic preset
    ``reappearance`` with long absences, generated under ``paths.data``), switching thresholds calibrated
    on val, scored on test; the report goes to ``out``. ``backbone``: ``detector`` (the stream's own
    YOLOv5 P3 layers, the CPU demo's) or ``resnet50`` (SiamCAR's, ``uavfuse.tracker.resnet``), started from
    ``checkpoint`` when set (a local SiamCAR model or ResNet-50 file, ``uavfuse.tracker.checkpoint``);
    ``pairs_workers``: DataLoader processes cropping the training pairs."""

    methods: list[str] = field(default_factory=lambda: ["ir", "rgb", "dbf"])
    configurations: list[str] = field(
        default_factory=lambda: ["detect", "detect_track_peak", "detect_track_verify"]
    )
    data: list[str] = field(default_factory=lambda: ["default", "reappearance"])
    reappearance: SynthConfig = field(default_factory=lambda: SynthConfig(name="reappearance"))
    backbone: str = "detector"
    checkpoint: str | None = None
    siamcar: TrackerStageConfig = _tracker_stage("siamcar", max_steps=200, lr0=0.01)
    gaussian: TrackerStageConfig = _tracker_stage("gaussian", max_steps=60, lr0=1e-3)
    evidential: TrackerStageConfig = _tracker_stage("evidential", max_steps=100, lr0=1e-3)
    verify: TrackerStageConfig = _tracker_stage("verify", max_steps=100, lr0=0.01, optimizer="adam")
    pairs_gap: int = 20
    pairs_shift: float = 0.15
    pairs_scale: float = 0.2
    pairs_workers: int = 0
    workers: int = 2
    out: str = "${paths.reports}/detect_track"


@dataclass
class PathsConfig:
    """Where a study reads and writes; ``root`` is ``$UAVFUSE_ROOT`` or the start directory."""

    root: str = "${oc.env:UAVFUSE_ROOT,.}"
    data: str = "${paths.root}/data"
    artifacts: str = "${paths.root}/artifacts"
    reports: str = "${paths.root}/reports"
    mlflow_artifacts: str = "${paths.root}/mlartifacts"


def _study_data() -> StreamDataConfig:
    return StreamDataConfig(root="${paths.data}/synth/${dataset.synth.name}")


def _study_logger() -> LoggerConfig:
    return LoggerConfig(tracking_uri="sqlite:///${paths.root}/mlflow.db", experiment_name="${study}")


@dataclass
class StudyConfig:
    """The root config (module docs). ``task``: what ``uavfuse run`` does — ``study`` (train, evaluate,
    report) or ``robustness`` (the trained study under corruptions); ``study``: the MLflow experiment
    and ``reports/<study>/`` folder;
    ``stream_workers``: processes training (seed, modality) streams side by side, the cores split
    between them; ``img_size``: network input [H, W] per modality (null = the study's IR 512×640, RGB
    640×640); ``stream_overrides``: per modality, ``data`` / ``model`` / ``train`` values that differ from
    the shared ones for that stream only; ``phase``: all | train | eval (a sweep's two phases; eval jobs
    never train); ``profile``: print the study's wall time per phase at its end
    (:mod:`uavfuse.studies.phases`)."""

    task: str = "study"
    study: str = "default"
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    modalities: list[str] = field(default_factory=lambda: ["infrared", "visible"])
    stream_workers: int = 1
    img_size: dict[str, Any] = field(default_factory=lambda: {"infrared": None, "visible": None})
    stream_overrides: dict[str, Any] = field(default_factory=dict)
    phase: str = "all"
    profile: bool = False
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    data: StreamDataConfig = field(default_factory=_study_data)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: LoggerConfig = field(default_factory=_study_logger)
    eval: EvalConfig = field(default_factory=EvalConfig)
    bench: BenchConfig = field(default_factory=BenchConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    stats: StatsConfig = field(default_factory=StatsConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    degrade: DegradeConfig = field(default_factory=DegradeConfig)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)
    detect_track: DetectTrackConfig = field(default_factory=DetectTrackConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)


@dataclass
class DetectWeights:
    """Weight files (a detector state_dict, e.g. an evidential stage's ``weights.pt``) per modality that
    replace the study's trained detectors; the architecture is still the study's."""

    visible: str | None = None
    infrared: str | None = None


@dataclass
class DetectConfig:
    """``uavfuse detect`` (``conf/detect.yaml``, registered as ``detect_schema``): run a trained study on
    an RGB + thermal video pair. ``visible`` / ``infrared``: the videos (either may be left out: one
    stream), or ``sequence``: an Anti-UAV sequence folder (labels there give Acc). ``study``: the study of
    ``experiments/<study>.yaml`` (its detectors for ``seed``, its input sizes and threshold), composed
    with ``study_overrides`` (quoted on the command line: ``'study_overrides=["paths.root=/x"]'``);
    ``weights``: files instead of the study's detectors. ``method``: null = ``dbf`` with two streams, the
    stream's own (``ir`` / ``rgb``) with one; ``theta_cls``: ``auto`` (the θ the study's evaluation
    calibrated for this method, read from its manifest) or a number. ``video``: write ``annotated.mp4``;
    ``batch_size``: paired frames per forward pass; ``device``: null = the study's
    ``trainer.accelerator``; ``tracking``: ``peak`` or ``verify`` runs detect-track with the detect-track
    study's trackers and thresholds for this seed and method (``make run EXP=detect_track`` first)."""

    visible: str | None = None
    infrared: str | None = None
    sequence: str | None = None
    study: str = "default"
    seed: int = 0
    study_overrides: list[str] = field(default_factory=list)
    weights: DetectWeights = field(default_factory=DetectWeights)
    method: str | None = None
    lam: float = 1.0
    encoding: str = "vacuous"
    theta_cls: Any = "auto"
    out: str = "outputs/detect"
    video: bool = True
    batch_size: int = 1
    device: str | None = None
    tracking: str | None = None


SYNTH_KEYS = ("dataset.synth", "detect_track.reappearance")
"""The synthetic generator's configs in a study (their mappings, e.g. ``attributes.tc_contrast``, are
checked by the generator's :func:`~uavfuse.data.synth.config.validate_config`)."""
STREAM_OVERRIDE_GROUPS = ("data", "model", "train")
"""The groups ``stream_overrides.<modality>`` may change (what one stream trains on and how)."""


def _known_keys(key: str, values: Any, known: tuple[str, ...], what: str) -> None:
    for name in values or ():
        if name not in known:
            raise ConfigError(f"{key}.{name}: unknown {what}; known: {', '.join(known)}")


def stream_overrides(cfg: DictConfig, modality: str) -> dict[str, Any]:
    """``stream_overrides.<modality>`` of the study config ``cfg`` as a plain dict (empty when unset), each
    group checked against the schema of the group it changes; ConfigError naming the full key otherwise."""
    node = OmegaConf.select(cfg, f"stream_overrides.{modality}")
    overrides = OmegaConf.to_container(node, resolve=True) if node is not None else {}
    key = f"stream_overrides.{modality}"
    for group, values in overrides.items():
        if group not in STREAM_OVERRIDE_GROUPS:
            raise ConfigError(f"{key}.{group}: cannot differ per stream (allowed: {STREAM_OVERRIDE_GROUPS})")
        try:
            OmegaConf.merge(cfg[group], values)
        except OmegaConfBaseException as err:
            raise ConfigError(f"{key}.{err.full_key or group}: {str(err).splitlines()[0]}") from None
    return overrides


def stream_cfg(cfg: DictConfig, modality: str) -> DictConfig:
    """``cfg`` as one stream sees it: ``data.img_size`` set to this modality's input size, then
    ``stream_overrides.<modality>`` merged on top (e.g. a longer baseline budget for the harder stream),
    each checked against its group's schema (:func:`uavfuse.config.stream_overrides`)."""
    sized = OmegaConf.to_container(cfg, resolve=True)
    sized["data"]["img_size"] = (cfg.get("img_size") or {}).get(modality)
    return OmegaConf.merge(OmegaConf.create(sized), stream_overrides(cfg, modality))


def stream_group(cfg: DictConfig, modality: str, group: str) -> Any:
    """``group`` (one of :data:`STREAM_OVERRIDE_GROUPS`) of the study config ``cfg`` as stream ``modality``
    has it, ``stream_overrides.<modality>.<group>`` merged on top, as its schema's dataclass: one group
    of :func:`stream_cfg` without copying the whole config (``data.img_size`` is left as ``cfg`` has it)."""
    node = cfg[group]
    resolved = OmegaConf.to_container(node, resolve=True)  # interpolations resolve against the whole config
    merged = OmegaConf.merge(resolved, stream_overrides(cfg, modality).get(group, {}))
    return group_config({group: merged}, group, OmegaConf.get_type(node))


def group_config(cfg: Any, name: str, schema: type) -> Any:
    """The ``name`` group of ``cfg`` (a config node or mapping; absent: the defaults) as a ``schema``
    instance, interpolations resolved; ConfigError naming the group for an unknown key or a wrong type."""
    node = cfg.get(name) if isinstance(cfg, Mapping | DictConfig) else None
    node = {} if node is None else node
    if isinstance(node, DictConfig):  # resolve interpolations (e.g. ${study}) while attached to the root
        node = OmegaConf.to_container(node, resolve=True)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), node)
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ConfigError(f"config group {name!r}: {err}") from err


def eval_config(cfg: DictConfig | Mapping[str, Any]) -> EvalConfig:
    """The ``eval`` group of a study config as an :class:`EvalConfig`, its methods, encodings, θ_cls and
    Acc variant checked (ConfigError otherwise)."""
    node = OmegaConf.merge(OmegaConf.structured(EvalConfig), cfg.get("eval") or {})
    ev = EvalConfig(**OmegaConf.to_container(node, resolve=True))
    unknown = sorted(set(ev.methods) - set(METHODS)) + sorted(set(ev.encodings) - set(ENCODINGS))
    if unknown:
        raise ConfigError(
            f"eval: unknown methods/encodings {unknown}; methods {METHODS}, encodings {ENCODINGS}"
        )
    check_theta(ev.theta_cls)
    check_acc_variant(ev.acc_variant)
    return ev


def check_study_config(cfg: DictConfig) -> None:
    """The keys struct mode leaves unchecked (module docs): ``modalities`` and the modality keys of
    ``img_size`` and ``stream_overrides`` must be known modalities, each stream override a valid delta of
    ``data`` / ``model`` / ``train``, the keys of ``degrade.corruptions`` known scopes, and the synthetic
    configs of :data:`SYNTH_KEYS` valid. ConfigError naming the key otherwise."""
    for modality in cfg.modalities:
        if modality not in MODALITIES:
            raise ConfigError(f"modalities: unknown modality {modality!r}; known: {', '.join(MODALITIES)}")
    _known_keys("img_size", cfg.img_size, MODALITIES, "modality")
    _known_keys("stream_overrides", cfg.stream_overrides, MODALITIES, "modality")
    for modality in cfg.stream_overrides or ():
        stream_overrides(cfg, modality)
    _known_keys("degrade.corruptions", cfg.degrade.corruptions, SCOPES, "scope")
    if "stats" in cfg:
        stats_config(cfg.stats)
    for key in SYNTH_KEYS:
        try:
            validate_config(as_synth_config(OmegaConf.select(cfg, key)))
        except ConfigError as err:
            raise ConfigError(f"{key}: {err}") from None


@functools.cache
def register_configs() -> None:
    """Register :class:`StudyConfig` as ``study_schema``, :class:`DetectConfig` as ``detect_schema`` and
    the synthetic generator's schemas, once per process (storing a schema costs about 0.4 s)."""
    from hydra.core.config_store import ConfigStore

    register_synth_configs()
    ConfigStore.instance().store(name=SCHEMA_NAME, node=StudyConfig)
    ConfigStore.instance().store(name="detect_schema", node=DetectConfig)
