import multiprocessing as mp
import time
from pathlib import Path

import pytest

from uavfuse.errors import ConfigError
from uavfuse.workflow.artifacts import ArtifactStore, artifact_key


def test_key_is_stable_and_order_independent():
    a = artifact_key("baseline", {"lr": 0.01, "epochs": 3, "nested": {"b": 1, "a": [1, 2]}})
    b = artifact_key("baseline", {"nested": {"a": [1, 2], "b": 1}, "epochs": 3, "lr": 0.01})
    assert a == b and len(a) == 16


def test_key_changes_with_config_stage_and_upstream():
    base = artifact_key("gaussian", {"lr": 0.001}, {"baseline": "abc"})
    assert artifact_key("gaussian", {"lr": 0.002}, {"baseline": "abc"}) != base
    assert artifact_key("evidential", {"lr": 0.001}, {"baseline": "abc"}) != base
    assert artifact_key("gaussian", {"lr": 0.001}, {"baseline": "abd"}) != base


def test_key_rejects_non_json_values():
    with pytest.raises(TypeError, match="JSON-like"):
        artifact_key("x", {"f": object()})


def test_build_once_then_reuse(tmp_path):
    store = ArtifactStore(tmp_path)
    calls = []

    def build(work: Path):
        calls.append(work)
        (work / "weights.txt").write_text("w")
        return {"epochs_done": 3}

    art, built = store.get_or_build("baseline", {"seed": 0}, build)
    assert built and (art.path / "weights.txt").read_text() == "w"
    assert art.meta["result"] == {"epochs_done": 3} and art.meta["config"] == {"seed": 0}
    again, built_again = store.get_or_build("baseline", {"seed": 0}, build)
    assert not built_again and again.path == art.path and len(calls) == 1


def test_crash_leaves_nothing_final_and_next_attempt_resumes(tmp_path):
    store = ArtifactStore(tmp_path)

    def crashing(work: Path):
        (work / "last.ckpt").write_text("epoch 2")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        store.get_or_build("baseline", {"seed": 1}, crashing)
    key = artifact_key("baseline", {"seed": 1})
    assert store.find("baseline", key) is None

    seen = {}

    def resuming(work: Path):
        seen["resumed_from"] = (work / "last.ckpt").read_text()
        (work / "final.ckpt").write_text("done")

    art, built = store.get_or_build("baseline", {"seed": 1}, resuming)
    assert built and seen["resumed_from"] == "epoch 2"
    assert not art.path.with_name(f"{key}.partial").exists()


def _slow_build(root: str, counter: str) -> None:
    def build(work: Path):
        with open(counter, "a") as fh:
            fh.write("x")
        time.sleep(0.2)
        (work / "out").write_text("1")

    ArtifactStore(root).get_or_build("shared", {"k": 1}, build)


def test_parallel_jobs_build_once(tmp_path):
    counter = tmp_path / "count"
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_slow_build, args=(str(tmp_path / "store"), str(counter))) for _ in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(300)  # bounds a hang only
    assert all(p.exitcode == 0 for p in procs)
    assert counter.read_text() == "x"


def test_read_only_store_reuses_but_never_builds(tmp_path):
    ArtifactStore(tmp_path).get_or_build("baseline", {"seed": 0}, lambda work: None)
    store = ArtifactStore(tmp_path, read_only=True)
    _, built = store.get_or_build("baseline", {"seed": 0}, lambda work: pytest.fail("must not build"))
    assert not built
    with pytest.raises(ConfigError, match="read-only"):
        store.get_or_build("baseline", {"seed": 1}, lambda work: pytest.fail("must not build"))
