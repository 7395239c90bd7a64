"""Workflow pieces that need no training: job expansion and the stream builders' lifetime."""

import multiprocessing
import os
import time

import pytest
from omegaconf import OmegaConf

from uavfuse.config import EvalConfig
from uavfuse.errors import ConfigError
from uavfuse.workflow.artifacts import ArtifactStore
from uavfuse.workflow.evaluations import eval_jobs
from uavfuse.workflow.streams import build_streams
from uavfuse.workflow.workers import die_with_parent


def _orphan(parent: int) -> None:
    die_with_parent(parent)
    time.sleep(30)
    os._exit(0)


def test_stream_builder_exits_once_its_parent_is_gone():
    child = multiprocessing.get_context("fork").Process(target=_orphan, args=(os.getpid() + 10**6,))
    child.start()
    child.join(timeout=20)  # bounds a hang only: the child sleeps 30 s unless it exits on its own
    assert child.exitcode == 1


def test_stream_builder_stays_while_its_parent_lives():
    child = multiprocessing.get_context("fork").Process(target=_orphan, args=(os.getpid(),))
    child.start()
    child.join(timeout=2.5)
    assert child.is_alive()
    child.kill()
    child.join()


def test_lambda_varies_only_for_the_dbf_methods():
    jobs = eval_jobs([0, 1], EvalConfig(methods=["ir", "dbf"], lambdas=[0.5, 2.0], default_lambda=1.0))
    assert {(j.seed, j.method.name, j.method.lam) for j in jobs} == {(s, "ir", 1.0) for s in (0, 1)} | {
        (s, "dbf", lam) for s in (0, 1) for lam in (0.5, 2.0)
    }


def test_stream_workers_must_be_positive(tmp_path):
    cfg = OmegaConf.create({"stream_workers": 0, "seeds": [0], "modalities": ["infrared"]})
    with pytest.raises(ConfigError, match="stream_workers"):
        build_streams(cfg, ArtifactStore(tmp_path))
