"""Builders for tests that drive the study through its configs and console script (no tests here)."""

import sys
from pathlib import Path

from hydra import compose, initialize_config_dir

from uavfuse import cli
from uavfuse.config import register_configs

CONF = Path(__file__).resolve().parents[1] / "conf"


def run_cli(*args: str) -> None:
    """Run the ``uavfuse`` console script in-process; Hydra reports errors with SystemExit(1)."""
    saved = sys.argv
    sys.argv = ["uavfuse", *args]
    try:
        cli.main()
    finally:
        sys.argv = saved


def compose_study(overrides=(), conf: Path = CONF, hydra: bool = False):
    """The study config (``conf/config.yaml``) under ``overrides``; ``hydra`` adds the ``hydra`` node."""
    register_configs()
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=hydra)


def config_leaves(node, prefix=""):
    """(dotted key, value) of every leaf of a plain nested dict."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from config_leaves(value, f"{prefix}.{key}" if prefix else str(key))
    else:
        yield prefix, node
