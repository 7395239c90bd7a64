"""Where a stage's Trainer shows Lightning's bar: a single interactive process, unless switched off."""

from __future__ import annotations

import dataclasses

from uavfuse.workflow import training
from uavfuse.workflow.settings import parse_settings
from uavfuse.workflow.training import stage_trainer


def test_lightning_bar_only_in_an_interactive_process_and_when_allowed(tmp_path, monkeypatch):
    settings = parse_settings(
        {"data": {"root": str(tmp_path)}, "logger": {"enabled": False}, "train": {"precision": "32-true"}}
    )
    switched_off = dataclasses.replace(
        settings, trainer=dataclasses.replace(settings.trainer, progress_bar=False)
    )

    def has_bar(settings=settings, **kwargs) -> bool:
        trainer = stage_trainer(
            settings, tmp_path, max_steps=1, max_epochs=-1, logger=None, callbacks=[], **kwargs
        )
        return trainer.progress_bar_callback is not None

    monkeypatch.setattr(training, "interactive", lambda: True)
    assert has_bar()
    assert not has_bar(progress_bar=False)  # the gate's trainer
    assert not has_bar(switched_off)  # trainer.progress_bar=false
    monkeypatch.setattr(training, "interactive", lambda: False)  # a stream worker, a log file
    assert not has_bar()
