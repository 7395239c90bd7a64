"""The Snellius launcher configs render a valid sbatch script, without Slurm.

The study config is composed with ``experiment=paper hydra/launcher=snellius[_h100]``; the launcher is
instantiated from ``hydra.launcher`` as Hydra does and its own ``launch`` runs, so the plugin maps the
config to submitit's executor parameters exactly as on the cluster. Only the last step is replaced:
instead of calling ``sbatch``, the array's submission file is rendered (as submitit's
``SlurmExecutor`` renders it for a job array) and kept, and every job returns at once.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from submitit.slurm.slurm import SlurmExecutor

from uavfuse.config import register_configs

CONF = Path(__file__).resolve().parents[2] / "conf"
FLAG = re.compile(r"#SBATCH --[a-z][a-z-]*(=\S+)?")


def compose_launcher(overrides, tmp_path):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(
            config_name="config",
            overrides=["experiment=paper", f"hydra.sweep.dir={tmp_path / 'sweep'}", *overrides],
            return_hydra_config=True,
        )


class _Done:
    """A job that has finished (what ``launch`` collects with ``results()``)."""

    def results(self):
        return [None]


def render_sbatch(overrides, tmp_path, monkeypatch, jobs: int = 3) -> str:
    """The sbatch script ``make sweep … hydra/launcher=…`` would submit for an array of ``jobs``."""
    rendered: list[str] = []

    def submit_array(self, submissions):  # SlurmExecutor's array path, minus the sbatch call
        array = SlurmExecutor(self.folder, self.max_num_timeout)
        array.update_parameters(**self.parameters)
        array.parameters["map_count"] = len(submissions)
        rendered.append(array._make_submission_file_text(array._submitit_command_str, "test"))
        return [_Done() for _ in submissions]

    monkeypatch.setattr(SlurmExecutor, "affinity", classmethod(lambda cls: 2))  # "srun" is not here
    monkeypatch.setattr(SlurmExecutor, "_internal_process_submissions", submit_array)
    cfg = compose_launcher(overrides, tmp_path)
    launcher = instantiate(cfg.hydra.launcher)
    launcher.setup(hydra_context=None, task_function=lambda c: None, config=cfg)
    returns = launcher.launch([[f"seeds=[{seed}]"] for seed in range(jobs)], initial_job_idx=0)
    assert len(returns) == jobs and len(rendered) == 1
    return rendered[0]


def sbatch_flags(script: str) -> dict[str, str]:
    return dict(re.findall(r"^#SBATCH --([a-z-]+)=(\S+)$", script, flags=re.M))


def check_valid(script: str, tmp_path: Path) -> None:
    """A bash script whose every #SBATCH line is a well-formed long option, with bash's syntax check."""
    assert script.startswith("#!/bin/bash\n")
    for line in script.splitlines():
        if line.startswith("#SBATCH"):
            assert FLAG.fullmatch(line), line
    path = tmp_path / "job.sh"
    path.write_text(script)
    subprocess.run([shutil.which("bash") or "/bin/bash", "-n", str(path)], check=True)


@pytest.mark.parametrize(
    ("launcher", "partition", "cpus"),
    [("snellius", "gpu_a100", "18"), ("snellius_h100", "gpu_h100", "16")],
)
def test_snellius_renders_a_valid_sbatch_script_with_the_configured_resources(
    launcher, partition, cpus, tmp_path, monkeypatch
):
    script = render_sbatch([f"hydra/launcher={launcher}"], tmp_path, monkeypatch)
    check_valid(script, tmp_path)
    flags = sbatch_flags(script)
    assert flags["partition"] == partition
    assert flags["gpus-per-node"] == "1"
    assert flags["cpus-per-task"] == cpus
    assert flags["mem"] == "120GB"
    assert flags["time"] == "720"
    assert flags["nodes"] == "1" and flags["ntasks-per-node"] == "1"
    assert flags["array"] == "0-2%3"  # three jobs, fewer than array_parallelism
    assert flags["signal"] == "USR2@120"
    assert str(tmp_path / "sweep" / ".submitit") in flags["output"]
    assert "account" not in flags  # none configured: SBATCH_ACCOUNT or the user's default applies

    lines = script.splitlines()
    setup = lines.index("# setup")
    command = next(i for i, line in enumerate(lines) if line.startswith("srun "))
    assert lines[setup + 1 : setup + 4] == [
        "module purge",
        "module load 2023",
        "module load Python/3.11.3-GCCcore-12.3.0",
    ]
    assert re.fullmatch(r"source \S+/\.venv/bin/activate", lines[setup + 4])
    assert lines[setup + 5] == "export OMP_NUM_THREADS=1"
    assert setup + 5 < command
    assert "-m submitit.core._submit" in lines[command]


def test_array_parallelism_caps_the_running_jobs(tmp_path, monkeypatch):
    script = render_sbatch(["hydra/launcher=snellius"], tmp_path, monkeypatch, jobs=25)
    assert sbatch_flags(script)["array"] == "0-24%24"


@pytest.mark.parametrize(
    "override",
    ["hydra.launcher.account=proj123", "+hydra.launcher.additional_parameters.account=proj123"],
)
def test_the_account_can_be_passed_on_the_command_line(override, tmp_path, monkeypatch):
    script = render_sbatch(["hydra/launcher=snellius", override], tmp_path, monkeypatch)
    check_valid(script, tmp_path)
    assert sbatch_flags(script)["account"] == "proj123"


def test_the_venv_of_the_setup_lines_follows_uavfuse_venv(tmp_path, monkeypatch):
    monkeypatch.setenv("UAVFUSE_VENV", "/projects/me/venv")
    script = render_sbatch(["hydra/launcher=snellius"], tmp_path, monkeypatch)
    assert "source /projects/me/venv/bin/activate" in script.splitlines()
