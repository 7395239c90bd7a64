"""The ``uavfuse`` console script: ``uavfuse <command words> [hydra overrides]``, and every Hydra task.

``main()`` matches the leading words of ``sys.argv`` against ``COMMANDS``, removes them from
``sys.argv`` and runs the command's task under ``hydra.main`` with the repository's ``conf/`` folder
(the package is installed editable) and the command's primary config. Everything after the words is
Hydra's: overrides (``key=value``), ``--help``, ``--cfg job``, ``-m`` and so on; with no command words
(``uavfuse -m experiment=paper``) the command is ``run``. The tasks below are thin: each calls one
study (:mod:`uavfuse.studies`), one plain function of the main study (:mod:`uavfuse.studies.main.study`)
or the synthetic generator, and prints
its result. They import that code when they run, so ``uavfuse --help`` stays fast.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from omegaconf import DictConfig

STARTED = time.perf_counter()  # when the command began: ``detect`` times its imports from here
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
STUDY_CONFIG = "config"  # the study's primary config (``conf/config.yaml``)


@dataclass(frozen=True)
class Command:
    """One CLI command: its words, Hydra primary config (in ``conf/``), task (a function of this module),
    a one-line help and Hydra overrides put before the user's (who can override them in turn)."""

    words: tuple[str, ...]
    config_name: str
    target: str
    help: str
    overrides: tuple[str, ...] = ()


# A command that only prints writes no run folder, saved config or log file.
WRITES_NOTHING = ("hydra.run.dir=.", "hydra.output_subdir=null", "hydra/job_logging=stdout")


COMMANDS: tuple[Command, ...] = (
    Command(
        ("data", "synth"),
        "data_synth",
        "synth",
        "write the synthetic Anti-UAV RGB-T dataset (synth=tiny|default|paper out=<dir> seed=<n>)",
    ),
    Command(
        ("run",),
        STUDY_CONFIG,
        "run",
        "the main job: train, record, fuse, evaluate, benchmark, report (experiment=default|smoke|paper);"
        " experiment=robustness: the trained study under corruptions; experiment=detect_track: detect-track",
    ),
    Command(
        ("train",),
        STUDY_CONFIG,
        "train",
        "train (or reuse) both streams' stages and the gate",
    ),
    Command(("infer",), STUDY_CONFIG, "infer", "per-frame records of both streams on every split"),
    Command(
        ("detect",),
        "detect",
        "detect",
        "run a trained study on an RGB + thermal video pair (visible=<mp4> infrared=<mp4> | sequence=<dir>)"
        " → annotated.mp4, frames.jsonl, summary.json",
        WRITES_NOTHING,
    ),
    Command(("report",), STUDY_CONFIG, "report", "rebuild reports/<study>/ from the MLflow runs"),
    Command(
        ("plan",),
        STUDY_CONFIG,
        "plan",
        "the dry run of a sweep: its jobs, launcher, training budget and GPU-hours; launches nothing",
        WRITES_NOTHING,
    ),
    Command(
        ("bench",),
        STUDY_CONFIG,
        "bench",
        "the efficiency table: params, GFLOPs, FPS per method",
    ),
)
DEFAULT_COMMAND = ("run",)


def usage(commands: tuple[Command, ...] = COMMANDS) -> str:
    """The command list printed by ``uavfuse --help`` and for an unknown command."""
    width = max(len(" ".join(c.words)) for c in commands)
    lines = [
        "usage: uavfuse <command> [hydra overrides, e.g. key=value | --help | --cfg job]",
        "",
        "commands:",
    ]
    lines += [f"  {' '.join(c.words):{width}s}  {c.help}" for c in commands]
    lines += ["", "Run `uavfuse <command> --help` for that command's config groups and options."]
    return "\n".join(lines)


def find_command(args: list[str]) -> Command | None:
    """The command whose words start ``args`` (the longest match), or None."""
    matches = [c for c in COMMANDS if tuple(args[: len(c.words)]) == c.words]
    return max(matches, key=lambda c: len(c.words)) if matches else None


# --- the Hydra tasks ----------------------------------------------------------------------------------
def synth(cfg: DictConfig) -> None:
    """``uavfuse data synth``: generate ``cfg.synth`` into ``cfg.out`` (relative to the start directory)."""
    from uavfuse.data.synth import generate_dataset
    from uavfuse.data.synth.config import as_synth_config

    summary = generate_dataset(
        as_synth_config(cfg.synth),
        Path(cfg.out),
        overwrite=bool(cfg.overwrite),
        num_workers=int(cfg.num_workers),
    )
    what = "generated" if summary.created else "already complete (same config hash), nothing done"
    print(f"synthetic dataset at {summary.root}: {what} in {summary.seconds:.1f} s")
    for split, names in summary.splits.items():
        print(f"  {split:5s} {len(names):4d} sequences, {summary.frames[split]:6d} frames per modality")
    print("  presence " + ", ".join(f"{m} {p:.3f}" for m, p in summary.presence.items()))
    print("  attributes (sequences) " + ", ".join(f"{k} {v}" for k, v in summary.attribute_counts.items()))
    print(f"  config_hash {summary.config_hash}")


def run(cfg: DictConfig) -> None:
    """``uavfuse run``: the study that ``task`` names (``uavfuse.studies.TASKS``): the main job (or, under
    ``-m``, one sweep job), ``task=robustness`` (``experiment=robustness``) the robustness study of the
    trained main job, ``task=detect_track`` (``experiment=detect_track``) its detect-track study."""
    from uavfuse.studies import study_of

    result = study_of(cfg).run()
    summary = "" if result is None else result.summary()
    if summary:
        print(summary)


def train(cfg: DictConfig) -> None:
    """``uavfuse train``: both streams' stages and a gate per encoding for every seed."""
    from uavfuse.studies.main import study as main_study

    for seed, artifacts in main_study.train_all(cfg).items():
        for encoding, gate in artifacts.gates.items():
            print(f"seed {seed}: gate ({encoding}) {gate.path}")


def infer(cfg: DictConfig) -> None:
    """``uavfuse infer``: per-frame records of both streams on every split for every seed."""
    from uavfuse.studies.main import study as main_study

    for seed, artifacts in main_study.infer_all(cfg).items():
        for split, streams in artifacts.records.items():
            for modality, artifact in streams.items():
                print(f"seed {seed} {split:5s} {modality:9s} {artifact.path / 'records.parquet'}")


def detect(cfg: DictConfig) -> None:
    """``uavfuse detect``: stream a video pair (or a sequence folder) through a trained study."""
    from uavfuse.streaming.detect import detect as run_detect

    summary = run_detect(cfg, started=STARTED)
    fps = summary["fps"]
    line = f"detect: {summary['frames']} frames, {summary['emitted_frames']} reported"
    line += f", {fps['end_to_end']:.1f} frames/s end to end ({fps['model']:.1f} in the networks)"
    if summary["acc"] is not None:
        line += f"; Acc {summary['acc']:.3f}"
    print(f"{line}\n  outputs in {Path(cfg.out).expanduser()}")


def report(cfg: DictConfig) -> None:
    """``uavfuse report``: rebuild ``reports/<study>/`` from MLflow."""
    from uavfuse.studies.main import study as main_study

    print(main_study.rebuild_report(cfg).summary())


def plan(cfg: DictConfig) -> None:
    """``uavfuse plan`` (``make sweep DRY=1``): print the plan of the sweep these overrides describe."""
    from hydra.core.hydra_config import HydraConfig

    from uavfuse.workflow.plan import sweep_plan

    print(sweep_plan(cfg, HydraConfig.get()).render())


def bench(cfg: DictConfig) -> None:
    """``uavfuse bench``: the efficiency run alone."""
    from uavfuse.studies.main import study as main_study

    result = main_study.bench_only(cfg)
    print("an identical bench run exists: nothing timed" if result is None else result.table.to_string())


def _study_checked(task: Callable[[DictConfig], None]) -> Callable[[DictConfig], None]:
    """``task`` run after :func:`uavfuse.config.check_study_config` (what struct mode cannot check)."""

    @functools.wraps(task)
    def run_task(cfg: DictConfig) -> None:
        from uavfuse.config import check_study_config

        check_study_config(cfg)
        task(cfg)

    return run_task


def _reporting_errors(task: Callable[[DictConfig], None]) -> Callable[[DictConfig], None]:
    """``task`` whose ``UavfuseError`` (bad data or config: the message names the file or key) ends the
    command with that one line on stderr and exit status 1, not a traceback. Under ``-m`` the error is
    raised as is, so Hydra records the job as failed."""

    @functools.wraps(task)
    def run_task(cfg: DictConfig) -> None:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        from uavfuse.errors import UavfuseError

        try:
            task(cfg)
        except UavfuseError as err:
            if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
                raise
            print(f"uavfuse: error: {err}", file=sys.stderr)
            raise SystemExit(1) from None

    return run_task


def main() -> None:
    """Entry point of the ``uavfuse`` console script (reads and rewrites ``sys.argv``)."""
    args = sys.argv[1:]
    if not args or args[0] in ("-h", "--help", "help"):
        print(usage())
        return
    command = find_command(args)
    if command is None and ("=" in args[0] or args[0].startswith("-")):  # `uavfuse -m experiment=...`
        command, args = find_command(list(DEFAULT_COMMAND)), [*DEFAULT_COMMAND, *args]
    if command is None:
        # "uavfuse data" lists the data commands; anything else lists them all
        below = tuple(c for c in COMMANDS if len(args) < len(c.words) and c.words[: len(args)] == tuple(args))
        print(f"uavfuse: unknown command {' '.join(args)!r}\n\n{usage(below or COMMANDS)}", file=sys.stderr)
        raise SystemExit(2)
    import hydra

    from uavfuse.config import register_configs
    from uavfuse.stages.common import quiet_lightning

    register_configs()
    quiet_lightning()
    task = globals()[command.target]
    task = _reporting_errors(_study_checked(task) if command.config_name == STUDY_CONFIG else task)
    sys.argv = [sys.argv[0], *command.overrides, *args[len(command.words) :]]
    hydra.main(config_path=str(CONF_DIR), config_name=command.config_name, version_base="1.3")(task)()


if __name__ == "__main__":
    main()
