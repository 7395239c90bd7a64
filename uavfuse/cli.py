"""The ``uavfuse`` console script: ``uavfuse <command words> [hydra overrides]``.

``main()`` matches the leading words of ``sys.argv`` against ``COMMANDS``, removes them from
``sys.argv`` and runs the command's task under ``hydra.main`` with the repository's ``conf/`` folder
(the package is installed editable) and the command's primary config. Everything after the words is
Hydra's: overrides (``key=value``), ``--help``, ``--cfg job``, ``-m`` and so on; with no command words
(``uavfuse -m experiment=paper``) the command is ``run``. A command's task is a
``"module:function"`` imported only when that command runs, so ``uavfuse --help`` stays fast and new
commands are one more row in ``COMMANDS``.
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass
from pathlib import Path

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


@dataclass(frozen=True)
class Command:
    """One CLI command: its words, Hydra primary config (in ``conf/``), task and a one-line help."""

    words: tuple[str, ...]
    config_name: str
    target: str
    help: str


COMMANDS: tuple[Command, ...] = (
    Command(
        ("data", "synth"),
        "data_synth",
        "uavfuse.data.synth.app:run",
        "write the synthetic Anti-UAV RGB-T dataset (synth=tiny|default|paper out=<dir> seed=<n>)",
    ),
    Command(
        ("run",),
        "config",
        "uavfuse.pipeline.app:run",
        "the main job: train, record, fuse, evaluate, benchmark, report (experiment=default|smoke|paper)",
    ),
    Command(
        ("train",),
        "config",
        "uavfuse.pipeline.app:train",
        "train (or reuse) both streams' stages and the gate",
    ),
    Command(
        ("infer",), "config", "uavfuse.pipeline.app:infer", "per-frame records of both streams on every split"
    ),
    Command(
        ("report",), "config", "uavfuse.pipeline.app:report", "rebuild reports/<study>/ from the MLflow runs"
    ),
    Command(
        ("bench",),
        "config",
        "uavfuse.pipeline.app:bench",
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


def _load(target: str):
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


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

    task = _load(command.target)
    sys.argv = [sys.argv[0], *args[len(command.words) :]]
    hydra.main(config_path=str(CONF_DIR), config_name=command.config_name, version_base="1.3")(task)()


if __name__ == "__main__":
    main()
