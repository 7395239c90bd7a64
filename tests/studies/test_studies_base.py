"""The studies' shared shape: the task table, and a folder study's run (steps in order, a report that
appears whole, its run under the study's parent, FAILED on an error)."""

from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from uavfuse.errors import ConfigError
from uavfuse.studies import TASKS, study_of
from uavfuse.studies.base import FolderStudy
from uavfuse.studies.phases import Phases


class Toy(FolderStudy):
    """Records the order of its steps; ``fail_in_write`` breaks the report half way."""

    name = "toy"
    title = "toy"

    def check(self):
        self.steps = ["check"]

    def build(self):
        self.steps.append("build")
        return 2

    def evaluate(self, built):
        self.steps.append("evaluate")
        return [n * built for n in self.progress("evaluate", [1, 2, 3], "items")]

    def write(self, evaluated, folder: Path):
        self.steps.append("write")
        (folder / "tables").mkdir()
        (folder / "tables" / "numbers.csv").write_text("n\n" + "\n".join(map(str, evaluated)) + "\n")
        if self.cfg.toy.fail_in_write:
            raise RuntimeError("the report broke half way")
        (folder / "findings.md").write_text("# toy\n")


def _cfg(tmp_path: Path, fail: bool = False):
    return OmegaConf.create(
        {
            "study": "toy_study",
            "task": "toy",
            "logger": {"tracking_uri": f"sqlite:///{tmp_path}/mlflow.db"},
            "paths": {"mlflow_artifacts": str(tmp_path / "mlartifacts")},
            "toy": {"out": str(tmp_path / "report"), "fail_in_write": fail, "knob": 3},
        }
    )


def _runs(cfg, kind: str):
    client = MlflowClient(cfg.logger.tracking_uri)
    experiment = client.get_experiment_by_name(cfg.study)
    return client.search_runs([experiment.experiment_id], filter_string=f"tags.kind = '{kind}'")


def test_every_task_names_a_study_and_an_unknown_one_names_the_key():
    assert set(TASKS) == {"study", "robustness", "detect_track"}
    with pytest.raises(ConfigError, match="task must be one of .*got 'robustnes'"):
        study_of(OmegaConf.create({"task": "robustnes"}))


def test_a_folder_study_runs_its_steps_in_order_and_logs_its_report_under_the_parent(tmp_path, capsys):
    cfg = _cfg(tmp_path)
    study = Toy(cfg)
    result = study.run()
    assert study.steps == ["check", "build", "evaluate", "write"]
    assert (tmp_path / "report" / "tables" / "numbers.csv").read_text() == "n\n2\n4\n6\n"
    (report,) = _runs(cfg, "toy")
    (parent,) = _runs(cfg, "study")
    assert (
        report.data.tags["mlflow.parentRunId"] == parent.info.run_id and result.run_id == report.info.run_id
    )
    assert report.data.params["toy.knob"] == "3" and parent.info.status == "FINISHED"
    assert result.summary().splitlines()[:2] == [
        f"toy report: {tmp_path / 'report' / 'findings.md'}",
        "  tables numbers",
    ]
    assert f"[toy] report      {tmp_path / 'report'}" in capsys.readouterr().out


def test_a_study_that_fails_leaves_no_report_and_a_failed_parent_run(tmp_path):
    cfg = _cfg(tmp_path, fail=True)
    with pytest.raises(RuntimeError, match="half way"):
        Toy(cfg).run()
    assert not (tmp_path / "report").exists() and list(tmp_path.glob(".*")) == []
    (parent,) = _runs(cfg, "study")
    assert parent.info.status == "FAILED" and _runs(cfg, "toy") == []


def test_phases_nest_by_name_add_up_and_print_a_table():
    phases = Phases()
    with phases.time("build"):
        with phases.time("build/records"):
            pass
    phases.add("build/records", 2.0)
    phases.add("evaluate", 6.0)
    assert list(phases.seconds) == ["build", "build/records", "evaluate"]
    assert phases.seconds["build/records"] >= 2.0 and phases.total() == phases.seconds["build"] + 6.0
    lines = phases.table().splitlines()
    assert lines[0].split() == ["phase", "seconds", "share"] and lines[2].startswith("  records ")
    assert lines[-1].split()[:2] == ["total", f"{phases.total():.1f}"]


def test_a_profiled_study_times_every_step_and_its_parts(tmp_path, capsys):
    cfg = _cfg(tmp_path)
    cfg.profile = True
    study = Toy(cfg)
    study.run()
    assert list(study.phases.seconds) == [
        "check",
        "tracking",
        "build",
        "evaluate",
        "evaluate/evaluate",
        "report",
    ]
    out = capsys.readouterr().out
    assert "[toy] wall time per phase" in out and "  evaluate " in out
