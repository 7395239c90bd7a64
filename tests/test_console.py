"""Plain console lines (uavfuse.console): format, how many, ETA and rates, with a hand-driven clock."""

from __future__ import annotations

import io
import itertools
import multiprocessing
import sys

import pytest

from uavfuse.console import Progress, ProgressLine, duration, interactive


class Clock:
    """A clock that moves only when told to."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def lines(capsys) -> list[str]:
    out = capsys.readouterr().out
    assert "\r" not in out
    return out.splitlines()


@pytest.mark.parametrize(
    ("seconds", "text"),
    [(0.2, "0 s"), (74.4, "74 s"), (250, "4 min 10 s"), (3599, "59 min 59 s"), (11100, "3 h 05 min")],
)
def test_duration(seconds, text):
    assert duration(seconds) == text


def test_a_stage_prints_start_a_few_progress_lines_with_eta_and_a_final_line(capsys):
    clock = Clock()
    line = ProgressLine("infrared seed 0", "baseline", 500, "steps", clock=clock)
    line.start()
    for step in range(1, 501):  # 0.5 s per step: 10 % of the budget (50 steps) takes under 30 s
        clock.now += 0.5
        line.update(step)
    line.finish(500)
    out = lines(capsys)
    assert out[0] == "[infrared seed 0] baseline    starts: 500 steps"
    assert out[1] == "[infrared seed 0] baseline    60/500 steps  2.0 steps/s  ETA 3 min 40 s"
    assert out[-1] == "[infrared seed 0] baseline    500/500 steps  2.0 steps/s  4 min 10 s"
    assert len(out) == 2 + 8  # one line each 30 s (60 steps): 60, 120, ..., 480


def test_a_long_stage_prints_at_most_one_line_per_tenth_of_its_budget(capsys):
    clock = Clock()
    line = ProgressLine("visible seed 1", "gaussian", 1000, "steps", clock=clock)
    line.start()
    for step in range(1, 1001):
        clock.now += 60.0
        line.update(step)
    line.finish(1000)
    progress = lines(capsys)[1:-1]
    assert [p.split()[4] for p in progress] == [f"{k}00/1000" for k in range(1, 10)]
    assert progress[0].endswith("100/1000 steps  0.017 steps/s  ETA 15 h 00 min")


def test_a_short_stage_prints_only_its_start_and_final_lines(capsys):
    clock = Clock()
    line = ProgressLine("seed 0", "gate vacuous", 6, "steps", clock=clock)
    line.start()
    for step in range(1, 7):
        clock.now += 0.1
        line.update(step)
    line.finish(6)
    assert lines(capsys) == [
        "[seed 0] gate vacuous  starts: 6 steps",
        "[seed 0] gate vacuous  6/6 steps  10.0 steps/s  1 s",
    ]


def test_a_resumed_stage_times_only_the_steps_it_runs(capsys):
    clock = Clock()
    line = ProgressLine("infrared seed 0", "evidential", 400, "steps", clock=clock)
    line.start(300)
    clock.now += 20.0
    line.finish(400)
    assert lines(capsys) == [
        "[infrared seed 0] evidential  resumes at 300/400 steps",
        "[infrared seed 0] evidential  400/400 steps  5.0 steps/s  20 s",
    ]


def test_progress_counts_work_and_skips_the_final_line_on_an_error(capsys):
    ticks = itertools.count().__next__  # one second per reading
    with Progress("infrared", "records val", 3, "frames", clock=ticks) as progress:
        progress.advance(2)
        progress.advance()
    assert lines(capsys) == [
        "[infrared] records val  starts: 3 frames",
        "[infrared] records val  3/3 frames  1.0 frames/s  3 s",
    ]
    with pytest.raises(RuntimeError), Progress("infrared", "records val", 3, "frames"):
        raise RuntimeError("inference failed")
    assert lines(capsys) == ["[infrared] records val  starts: 3 frames"]
    with Progress("synth tiny", "generate", 2, "seq", show=False) as progress:
        progress.advance(2)
    assert capsys.readouterr().out == ""


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_interactive_needs_a_terminal_and_no_parent_process(monkeypatch):
    monkeypatch.setattr(sys, "stdout", Terminal())
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: None)
    assert interactive()
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: object())  # a spawned stream worker
    assert not interactive()
    monkeypatch.setattr(multiprocessing, "parent_process", lambda: None)
    monkeypatch.setattr(sys, "stdout", io.StringIO())  # a log file or a pipe
    assert not interactive()
