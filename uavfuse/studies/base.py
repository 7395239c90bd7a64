"""The shape every study shares: check → build → evaluate → report, and the machinery around the steps.

A study (a :class:`Study` subclass) states its steps; :meth:`Study.run` runs them in order and owns
what they share: the study's MLflow parent run around all of them (:func:`study_tracking`, FAILED on
an error), worker processes with one progress line (:meth:`Study.in_workers`), the report folder
written through a temporary folder so that it appears whole (:func:`uavfuse.staging.staged_dir`), the
``kind=<name>`` MLflow run that holds it, the closing summary line (:class:`StudyResult`) and the wall
time per phase (:mod:`uavfuse.studies.phases`: every step, and the parts timed by :meth:`Study.phase`,
:meth:`Study.progress` and :meth:`Study.in_workers`).

- :meth:`~Study.check`: the config, the dataset and the trained seeds the study opens, before any work
  and before its MLflow run opens (a ``UavfuseError`` naming the key or the missing part);
- :meth:`~Study.build`: the artifacts the study needs (trained networks, records), content-addressed;
- :meth:`~Study.evaluate`: the numbers, from what was built;
- :meth:`~Study.report`: the report. A :class:`FolderStudy` writes its folder itself
  (:meth:`~FolderStudy.write`: tables, figures and ``findings.md``), staged and logged as a
  ``kind=<name>`` run; the main study rebuilds its report from its MLflow runs.

Under a Hydra multirun (``-m``) a job stops after :meth:`~Study.evaluate`: the sweep reports once.
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from omegaconf import DictConfig, OmegaConf

from uavfuse.console import ProgressLine, say
from uavfuse.staging import staged_dir
from uavfuse.studies.phases import Phases
from uavfuse.workflow.datasets import check_dataset
from uavfuse.workflow.mlflow_runs import Tracking, in_multirun, log_report_run, study_tracking
from uavfuse.workflow.workers import run_in_workers

PROGRESS_SECONDS = 20.0  # at most one progress line this often
T = TypeVar("T")


@dataclass(frozen=True)
class StudyResult:
    """What a study reported: its title, the report folder (``findings.md``, ``tables/``, ``figures/``)
    and the MLflow run that holds it."""

    title: str
    out: Path
    run_id: str | None

    def summary(self) -> str:
        """The closing lines: the report's findings, its tables and figures, and its run."""
        tables = sorted(p.stem for p in (self.out / "tables").glob("*.csv"))
        figures = sorted(p.name for p in (self.out / "figures").glob("*.png"))
        lines = [f"{self.title} report: {self.out / 'findings.md'}", f"  tables {', '.join(tables)}"]
        lines += [f"  figures {', '.join(figures)}"] if figures else []
        lines += [f"  MLflow run {self.run_id}"] if self.run_id else []
        return "\n".join(lines)


class Study(ABC):
    """One study of ``cfg`` (module docs): ``name`` is its ``task`` and config group, ``title`` how the
    console names it."""

    name: ClassVar[str]
    title: ClassVar[str]

    def __init__(self, cfg: DictConfig) -> None:
        self.cfg = cfg
        self.tracking: Tracking | None = None  # the study's MLflow tracking while it runs
        self.phases = Phases()
        self._step = ""  # the step running now: the parent of the phases timed inside it

    def check(self) -> None:
        """What this study needs of the config and the data (default: a usable dataset)."""
        check_dataset(self.cfg)

    @abstractmethod
    def build(self) -> Any:
        """The artifacts the study evaluates."""

    @abstractmethod
    def evaluate(self, built: Any) -> Any:
        """The study's numbers from ``built``."""

    @abstractmethod
    def report(self, evaluated: Any) -> Any:
        """The report of ``evaluated``; what it returns has a ``summary()`` for the console."""

    def run(self) -> Any:
        """check → build → evaluate → report under the study's parent run (None: a sweep's job). With
        ``profile=true`` the wall time per phase is printed at the end (:mod:`uavfuse.studies.phases`)."""
        result = None
        with contextlib.ExitStack() as stack:
            with self.step("check"):
                self.check()
            with self.step("tracking"):
                self.tracking = stack.enter_context(study_tracking(self.cfg))
            with self.step("build"):
                built = self.build()
            with self.step("evaluate"):
                evaluated = self.evaluate(built)
            if not in_multirun():
                with self.step("report"):
                    result = self.report(evaluated)
        if self.cfg.get("profile"):
            say(f"[{self.title}] wall time per phase\n{self.phases.table()}")
        return result

    @contextlib.contextmanager
    def step(self, name: str) -> Iterator[None]:
        """Time the block as the top-level phase ``name``; phases timed inside it are its parts."""
        self._step = name
        try:
            with self.phases.time(name):
                yield
        finally:
            self._step = ""

    def phase(self, name: str) -> contextlib.AbstractContextManager[None]:
        """Time the block as the part ``name`` of the step running now."""
        return self.phases.time(f"{self._step}/{name}" if self._step else name)

    def say(self, stage: str, text: str) -> None:
        """One console line: ``[<title>] <stage>  <text>``."""
        say(f"[{self.title}] {stage:11s} {text}")

    def progress(self, stage: str, items: Sequence[T], unit: str) -> Iterator[T]:
        """``items`` one by one, with one progress line for ``stage``."""
        with self._progress_line(stage, len(items), unit) as line:
            for done, item in enumerate(items, start=1):
                yield item
                line.update(done)

    def in_workers(
        self, stage: str, fn: Callable[..., Any], tasks: Sequence[tuple], workers: int, unit: str
    ) -> list[Any]:
        """``fn(*task)`` for every task in ``workers`` processes, with one progress line for ``stage``;
        results in task order."""
        with self._progress_line(stage, len(tasks), unit) as line:
            return run_in_workers(fn, tasks, max(1, workers), on_done=line.update)

    @contextlib.contextmanager
    def _progress_line(self, stage: str, total: int, unit: str) -> Iterator[ProgressLine]:
        """The block timed as the part ``stage`` of the running step, with its progress line (started,
        finished after ``total`` ``unit``)."""
        with self.phase(stage):
            line = ProgressLine(self.title, stage, total, unit, min_seconds=PROGRESS_SECONDS)
            line.start()
            yield line
            line.finish(total)


class FolderStudy(Study):
    """A study whose report is a folder it writes itself (:meth:`write`), staged so that it appears
    whole, and logged as its own ``kind=<name>`` run under the study's parent."""

    @property
    def out(self) -> Path:
        return Path(self.cfg[self.name].out)

    @abstractmethod
    def write(self, evaluated: Any, folder: Path) -> None:
        """Tables, figures and ``findings.md`` of ``evaluated`` into ``folder`` (the staged report)."""

    def params(self) -> dict[str, Any]:
        """The report run's parameters: the study's config group, resolved."""
        return {self.name: OmegaConf.to_container(self.cfg[self.name], resolve=True)}

    def report(self, evaluated: Any) -> StudyResult:
        """The report folder, written whole, and the ``kind=<name>`` run that holds it."""
        with staged_dir(self.out) as folder:
            self.write(evaluated, folder)
        run_id = log_report_run(self.tracking, self.name, self.out, self.params())
        self.say("report", str(self.out))
        return StudyResult(self.title, self.out, run_id)
