"""The dry run of ``make sweep`` (``uavfuse plan``, ``make sweep DRY=1``): what the sweep would launch and
what its training would cost. Nothing is launched, trained or written.

- Phase 1 (``uavfuse train -m phase=train``): the experiment's sweep with ``plan.train_pins`` (the
  evaluation axes the Makefile pins) added to its command line, so one training job per seed.
- Phase 2 (``uavfuse run -m phase=eval``): one job per combination of the swept axes
  (:func:`~uavfuse.workflow.sweep.sweep_axes`: ``hydra.sweeper.params`` and command-line sweeps), each
  with the evaluations :func:`~uavfuse.workflow.evaluations.expand_jobs` gives it; the report expects
  :func:`~uavfuse.workflow.sweep.expected_runs`.
- The launcher (``hydra.launcher``): this process, submitit's local processes or Slurm.
- The training budget of one seed (:mod:`uavfuse.workflow.budget`) and its hours: images / images per
  second, per stage phase and stream, per seed and for every seed phase 1 trains. The rate is
  ``plan.images_per_s`` when given (one figure for every phase), else measured here per phase and
  stream (:func:`~uavfuse.workflow.throughput.training_rates`, on the GPU when there is one). Training
  only: record inference, the gates (an MLP on beliefs, no images) and the evaluations are not in
  the estimate.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uavfuse.console import duration
from uavfuse.workflow.budget import GATE, PhaseBudget, TrainingBudget, training_budget
from uavfuse.workflow.evaluations import expand_jobs
from uavfuse.workflow.sweep import SWEPT_AXES, expected_runs, sweep_axes
from uavfuse.workflow.throughput import Rates, training_rates

TRAIN_COMMAND = "uavfuse train -m phase=train"
EVAL_COMMAND = "uavfuse run -m phase=eval"


def _hydra_value(value: Any) -> str:
    """``value`` as it reads on a Hydra command line: ``[0,1]``, ``auto``."""
    if isinstance(value, list):
        return "[" + ",".join(_hydra_value(v) for v in value) + "]"
    return str(value)


def _as_list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else [value]


@dataclass(frozen=True)
class SweepPhase:
    """The jobs of one phase: each job's value of every swept axis; ``evaluates`` whether its jobs run
    evaluations (phase 2) or train (phase 1); ``pins`` the overrides it adds."""

    name: str
    command: str
    jobs: tuple[dict[str, Any], ...]
    evaluates: bool
    pins: tuple[str, ...] = ()

    @property
    def varying(self) -> list[str]:
        """The axes whose value differs between jobs (one column each)."""
        return [k for k in SWEPT_AXES if len({_hydra_value(j[k]) for j in self.jobs}) > 1]

    @property
    def fixed(self) -> dict[str, Any]:
        """The axes every job shares, with their value."""
        return {k: self.jobs[0][k] for k in SWEPT_AXES if k not in self.varying}


def _sweep_view(cfg: DictConfig, hydra: DictConfig, pins: Sequence[str]) -> DictConfig:
    """What :func:`sweep_axes` reads of a sweep: the study's axes and ``hydra``'s sweeper params and
    task overrides, with ``pins`` appended to the overrides (as if given on the command line)."""
    return OmegaConf.create(
        {
            "seeds": OmegaConf.to_container(cfg.seeds, resolve=True),
            "eval": OmegaConf.to_container(cfg.eval, resolve=True),
            "hydra": {
                "sweeper": {"params": OmegaConf.to_container(hydra.sweeper.params or {}, resolve=False)},
                "overrides": {"task": [*hydra.overrides.task, *pins]},
            },
        }
    )


def _jobs(view: DictConfig) -> tuple[dict[str, Any], ...]:
    axes = sweep_axes(view)
    return tuple(dict(zip(axes, values, strict=True)) for values in itertools.product(*axes.values()))


def job_evaluations(job: Mapping[str, Any], default_lambda: float) -> int:
    """The evaluations one phase-2 job runs (its axes through :func:`expand_jobs`)."""
    axes = [_as_list(job[k]) for k in SWEPT_AXES]
    return len(expand_jobs(*axes, default_lambda))


@dataclass(frozen=True)
class Launcher:
    """Where the jobs run: a one-line ``description``, the time limit of one job (None: none) and how
    often a job that reaches it is requeued (it resumes from its checkpoints)."""

    description: str
    timeout_min: float | None = None
    requeues: int = 0

    def verdict(self, hours: float) -> str:
        """Whether a job of ``hours`` fits ``timeout_min``, with its requeues, or not."""
        limit = f"timeout_min={self.timeout_min:g} ({self.timeout_min / 60:.1f} h)"
        allowed = self.timeout_min / 60 * (1 + self.requeues)
        if hours * 60 <= self.timeout_min:
            return f"fits {limit}"
        requeues = f"{self.requeues} requeues ({allowed:.1f} h in all)"
        if hours <= allowed:
            return f"over {limit}: needs up to {requeues}, each resuming from the last checkpoint"
        return f"over {limit} even with its {requeues}: raise hydra.launcher.timeout_min"


def describe_launcher(launcher: DictConfig) -> Launcher:
    """The launcher of ``hydra.launcher``: Hydra's basic one, submitit's local or its Slurm one."""
    target = str(launcher.get("_target_", ""))
    kind = target.rsplit(".", 1)[-1]
    if kind == "SlurmLauncher":
        extra = launcher.get("additional_parameters") or {}
        account = (
            extra.get("account") or launcher.get("account") or "not set (SBATCH_ACCOUNT or your default)"
        )
        gpus = f"{launcher.gpus_per_node} GPU" if launcher.get("gpus_per_node") else "no GPU"
        description = (
            f"Slurm (submitit): partition {launcher.partition}, {gpus}, {launcher.cpus_per_task} CPUs, "
            f"{launcher.mem_gb} GB and {launcher.timeout_min} min per job (requeued up to "
            f"{launcher.max_num_timeout} times), at most {launcher.array_parallelism} jobs of an array at "
            f"once, account {account}"
        )
        return Launcher(description, float(launcher.timeout_min), int(launcher.max_num_timeout))
    if kind == "LocalLauncher":
        description = (
            f"submitit local: parallel processes on this machine, {launcher.cpus_per_task} CPUs and "
            f"{launcher.timeout_min} min per job"
        )
        return Launcher(description, float(launcher.timeout_min))
    if kind == "BasicLauncher":
        return Launcher("this process, one job after another (Hydra's basic launcher)")
    return Launcher(target)


@dataclass(frozen=True)
class SweepPlan:
    """Everything the dry run prints (:meth:`render`)."""

    experiment: str
    phases: tuple[SweepPhase, ...]
    evaluations: int
    report_cells: int
    default_lambda: float
    launcher: Launcher
    budget: TrainingBudget
    rates: Rates
    seeds: int

    def hours(self, phase: PhaseBudget) -> float | None:
        """Hours of one seed's ``phase`` at its rate (None: the gate, not estimated)."""
        if phase.stage == GATE:
            return None
        if phase.steps == 0:
            return 0.0
        return phase.images / self.rates.per_phase[(phase.stream, phase.label)] / 3600

    @property
    def hours_per_seed(self) -> float:
        return sum(h for p in self.budget.phases if (h := self.hours(p)) is not None)

    def render(self) -> str:
        lines = [
            f"sweep plan of experiment={self.experiment} (dry run: nothing is launched, trained or written)"
        ]
        for phase in self.phases:
            lines += self._render_phase(phase)
        lines.append(f"launcher: {self.launcher.description}")
        lines.append(
            f"training budget of one seed (split sizes from {self.budget.data}; "
            "samples are images, the gate's are records):"
        )
        lines += self._render_budget()
        lines += self._render_hours()
        return "\n".join(lines)

    def _render_phase(self, phase: SweepPhase) -> list[str]:
        count = f"{len(phase.jobs)} jobs"
        fixed = " ".join(f"{k}={_hydra_value(v)}" for k, v in phase.fixed.items())
        if not phase.evaluates:
            pins = " ".join(phase.pins) if phase.pins else "none: plan.train_pins is empty"
            what = f"{count}, evaluation axes pinned ({pins})"
        else:
            what = f"{count}, {self.evaluations} evaluations, {self.report_cells} report cells"
            what += f"; every job: {fixed}" if fixed else ""
        header = ["job", *phase.varying] + (["evaluations"] if phase.evaluates else [])
        rows = []
        for number, job in enumerate(phase.jobs):
            cells = [number, *(_hydra_value(job[k]) for k in phase.varying)]
            rows.append(cells + ([job_evaluations(job, self.default_lambda)] if phase.evaluates else []))
        return [f"{phase.name} (`{phase.command}`): {what}", *format_table(header, rows)]

    def _render_budget(self) -> list[str]:
        header = ["stage", "stream", "samples/epoch", "steps/epoch", "steps", "batch", "samples", "images/s",
                  "h/seed", f"h x{self.seeds} seeds"]  # fmt: skip
        rows = []
        for p in self.budget.phases:
            hours = self.hours(p)
            batch = f"{p.batch}x{p.accumulate}" if p.accumulate > 1 else str(p.batch)
            rate = self.rates.per_phase.get((p.stream, p.label))
            all_seeds = None if hours is None else hours * self.seeds
            rows.append([p.label, p.stream, p.samples, p.steps_per_epoch, p.steps, batch, p.images, rate,
                         hours, all_seeds])  # fmt: skip
        total = self.hours_per_seed
        rows.append(["total", "", "", "", "", "", "", "", total, total * self.seeds])
        return format_table(header, rows)

    def _render_hours(self) -> list[str]:
        what = "GPU-hours" if self.rates.on_gpu else "hours on this machine"
        total = self.hours_per_seed
        lines = [
            f"estimated {what}, training only (record inference, gates and evaluations not included); "
            f"images/s {self.rates.source}:",
            f"  {total:.2f} h ({duration(total * 3600)}) per seed, {total * self.seeds:.2f} h "
            f"({duration(total * self.seeds * 3600)}) for {self.seeds} seeds",
        ]
        jobs = self.phases[0].jobs
        if self.launcher.timeout_min and jobs:
            devices = max((p.devices for p in self.budget.phases), default=1)  # DDP: wall = total / devices
            per_job = max(len(_as_list(job["seeds"])) for job in jobs) * total / devices
            on = f" on {devices} GPUs" if devices > 1 else ""
            lines.append(
                f"  one training job: {per_job:.2f} h of training{on}, {self.launcher.verdict(per_job)}"
            )
        return lines


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return f"{value:,}"
    return f"{value:,.2f}" if isinstance(value, float) else str(value)


def format_table(header: Sequence[str], rows: Sequence[Sequence[Any]], indent: str = "  ") -> list[str]:
    """Aligned table lines under ``header``: a column of numbers (ints with thousands separators, floats
    to two decimals, None as ``-``, blanks allowed) right-aligned, any other column left-aligned."""
    texts = [[_cell(v) for v in row] for row in rows]
    widths = [max([len(h), *(len(r[i]) for r in texts)]) for i, h in enumerate(header)]
    numeric = [all(row[i] is None or row[i] == "" or isinstance(row[i], int | float) for row in rows)
               for i in range(len(header))]  # fmt: skip

    def line(cells: Sequence[str]) -> str:
        parts = [c.rjust(w) if num else c.ljust(w) for c, w, num in zip(cells, widths, numeric, strict=True)]
        return (indent + "  ".join(parts)).rstrip()

    return [line(header), *(line(r) for r in texts)]


def sweep_plan(cfg: DictConfig, hydra: DictConfig | None = None) -> SweepPlan:
    """The plan of the sweep ``cfg`` describes (``hydra``: its Hydra node, default ``cfg.hydra`` as the
    compose API returns it with ``return_hydra_config=True``)."""
    if hydra is None:
        hydra = cfg.hydra
        cfg = OmegaConf.masked_copy(cfg, [key for key in cfg if key != "hydra"])
    pins = tuple(cfg.plan.train_pins)
    train = SweepPhase("phase 1, train", TRAIN_COMMAND, _jobs(_sweep_view(cfg, hydra, pins)), False, pins)
    view = _sweep_view(cfg, hydra, ())
    evaluate = SweepPhase("phase 2, evaluate", EVAL_COMMAND, _jobs(view), True)
    default_lambda = float(cfg.eval.default_lambda)
    budget = training_budget(cfg)
    seeds = {seed for job in train.jobs for seed in _as_list(job["seeds"])}
    return SweepPlan(
        experiment=str(hydra.runtime.choices.get("experiment", cfg.study)),
        phases=(train, evaluate),
        evaluations=sum(job_evaluations(job, default_lambda) for job in evaluate.jobs),
        report_cells=len(expected_runs(view)),
        default_lambda=default_lambda,
        launcher=describe_launcher(hydra.launcher),
        budget=budget,
        rates=training_rates(cfg, budget),
        seeds=len(seeds),
    )
