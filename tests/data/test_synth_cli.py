"""The ``uavfuse`` console script, in process: command table, help, and ``data synth`` on the tiny preset."""

import json
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from uavfuse import cli
from uavfuse.data.synth.config import as_synth_config, config_hash

CONF = Path(__file__).resolve().parents[2] / "conf"


def run_cli(monkeypatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", ["uavfuse", *args])
    cli.main()


def test_data_synth_tiny_in_process(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_cli(monkeypatch, "data", "synth", "synth=tiny", "out=ds", "num_workers=1")
    manifest = json.loads((tmp_path / "ds" / "synth.json").read_text())
    expected = as_synth_config(OmegaConf.load(CONF / "synth" / "tiny.yaml"))
    assert manifest["config_hash"] == config_hash(expected)
    assert sorted(p.name for p in (tmp_path / "ds").iterdir()) == [
        "attributes.csv",
        "synth.json",
        "test",
        "train",
        "val",
    ]
    assert list((tmp_path / "outputs" / "data_synth").iterdir())  # Hydra's run dir, not the repo root


def test_seed_and_knob_overrides_reach_the_generator(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_cli(
        monkeypatch,
        "data",
        "synth",
        "synth=tiny",
        "out=ds",
        "seed=5",
        "synth.splits.train=1",
        "num_workers=1",
    )
    manifest = json.loads((tmp_path / "ds" / "synth.json").read_text())
    assert manifest["config"]["seed"] == 5 and manifest["config"]["splits"]["train"] == 1
    assert [r["name"] for r in manifest["sequences"]] == [
        "synth_train_0000",
        "synth_val_0000",
        "synth_test_0000",
    ]


def test_unknown_config_key_fails_in_struct_mode(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        run_cli(monkeypatch, "data", "synth", "synth=tiny", "out=ds", "synth.bogus=1")
    assert exc.value.code != 0
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("args", [[], ["--help"], ["-h"]])
def test_help_lists_the_commands(monkeypatch, capsys, args):
    run_cli(monkeypatch, *args)
    out = capsys.readouterr().out
    assert "usage: uavfuse" in out and "data synth" in out


@pytest.mark.parametrize("args", [["fit"], ["data"], ["data", "synthesize"]])
def test_unknown_command_prints_the_commands_and_exits_2(monkeypatch, capsys, args):
    with pytest.raises(SystemExit) as exc:
        run_cli(monkeypatch, *args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown command" in err and "data synth" in err


def test_command_table_matches_the_longest_prefix(monkeypatch):
    longer = cli.Command(("data", "synth", "more"), "x", "m:f", "a longer command")
    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, longer))
    assert cli.find_command(["data", "synth", "more", "k=v"]) is longer
    assert cli.find_command(["data", "synth", "k=v"]).config_name == "data_synth"
    assert cli.find_command(["reports"]) is None
    assert cli.find_command(["report", "study=x"]).target == "report"
    assert (CONF / f"{cli.find_command(['data', 'synth']).config_name}.yaml").is_file()
    assert cli.CONF_DIR == CONF


def test_bad_input_ends_with_one_line_naming_the_key(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("UAVFUSE_ROOT", str(tmp_path))
    with pytest.raises(SystemExit) as exit_:
        run_cli(monkeypatch, "run", "experiment=paper", f"data.root={tmp_path / 'nowhere'}")
    assert exit_.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"uavfuse: error: data.root={tmp_path / 'nowhere'}: no usable train split")
    assert "Traceback" not in "\n".join(err)
