"""Progress of a long phase in a log file: plain lines from the start, at most every 30 s, and at the
end, where a live bar would write nothing until it stops."""

from __future__ import annotations

import io
import subprocess
import sys

from forge.prior.progress import ProgressBar


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_log_gets_a_line_at_once_then_every_interval_and_at_the_end():
    log, clock = io.StringIO(), Clock()
    bar = ProgressBar(1000, "pretrain", True, stream=log, every_s=30.0, clock=clock)
    assert not bar.live  # a StringIO is no terminal
    for step in range(1, 1001):
        clock.t = step * 0.1  # 10 steps/s: 100 s in all
        bar.update(step, info=f"phi {step / 1000:.3f}")
    bar.close()
    lines = log.getvalue().splitlines()
    assert lines[0].startswith("pretrain: 1/1,000 (0 %)  phi 0.001")
    # one line at 0.1 s, then one each time 30 s have passed (30.1, 60.1, 90.1 s), then the final one
    assert [line.split("[")[-1] for line in lines] == ["0 s]", "30 s]", "60 s]", "90 s]", "100 s]"]
    assert lines[-1].startswith("pretrain: 1,000/1,000 (100 %)  phi 1.000")


def test_a_disabled_bar_writes_nothing():
    log = io.StringIO()
    bar = ProgressBar(10, "explore", False, stream=log)
    bar.update(5, episodes=1, value=0.5)
    bar.close()
    assert log.getvalue() == ""


def test_forge_pretrain_redirected_to_a_file_writes_progress_lines(tmp_path):
    log = tmp_path / "pretrain.log"
    with open(log, "w") as fh:
        proc = subprocess.run(
            [sys.executable, "-m", "forge.cli", "pretrain", "--embodiment", "cheetah", "--explore-steps", "1200",
             "--train-steps", "100", "--out", str(tmp_path / "prior"), "--set", "threads=1",
             "--set", "explore.seed_steps=1000", "--set", "cov_samples=500"],
            stdout=fh, stderr=subprocess.STDOUT, timeout=600)
    text = log.read_text()
    assert proc.returncode == 0, text
    explore = [line for line in text.splitlines() if line.startswith("explore: ")]
    train = [line for line in text.splitlines() if line.startswith("pretrain: ")]
    assert len(explore) >= 2 and explore[-1].startswith("explore: 1,200/1,200 (100 %)")  # the first at once
    assert train and train[-1].startswith("pretrain: 100/100 (100 %)")
