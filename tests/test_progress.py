"""Progress: plain lines when stdout is not a terminal, a bar on one, nothing with --quiet."""

from __future__ import annotations

import contextlib
import io

import pytest
import yaml
from support import grip_task, talos_mission, talos_robot

import sotseq.progress as prog
from sotseq.cli.main import EXIT_OK, main
from sotseq.progress import configure, progress


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture(autouse=True)
def auto_mode():
    configure("auto")
    yield
    configure("auto")


def test_plain_lines_are_throttled_and_carry_no_carriage_return():
    out, clock = io.StringIO(), Clock()
    with progress(10, "baseline", "tasks", stream=out, clock=clock) as bar:
        for k, dt in enumerate([1.0, 1.0, 4.0, 1.0, 6.0]):  # lines after 6 s and 13 s
            clock.now += dt
            bar.update(k + 1, status=f"task {k + 2} of 10")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines == [
        "baseline: 3/10 tasks, ETA 14 s; task 4 of 10 [6.0 s]",
        "baseline: 5/10 tasks, ETA 13 s; task 6 of 10 [13.0 s]",
        "baseline: 5/10 tasks, done; task 6 of 10 [13.0 s]",
    ]


def test_a_spinner_says_when_it_is_done_and_log_lines_go_through():
    out, clock = io.StringIO(), Clock()
    with progress(None, "verification at dt/5", stream=out, clock=clock) as bar:
        bar.log("a result line")
        clock.now += 2.5
    assert out.getvalue().splitlines() == [
        "a result line",
        "verification at dt/5: done [2.5 s]",
    ]


def test_quiet_writes_nothing():
    configure("quiet")
    out = io.StringIO()
    with progress(3, "optimize", stream=out) as bar:
        bar.update(advance=1, status="iter 1")
        bar.log("not shown either")
    assert out.getvalue() == ""


def test_a_terminal_gets_one_live_bar_for_nested_progress():
    out = Terminal()
    with progress(None, "sotseq baseline", stream=out), progress(4, "baseline", stream=out) as b:
        b.update(2, status="task 3 of 4: reach")
        assert prog._live is not None
    assert prog._live is None  # stopped by the outer one
    text = out.getvalue()
    assert "sotseq baseline" in text and "baseline" in text and "ETA" in text
    assert "task 3 of" in text  # the status, cut to the 80 columns of a StringIO console


def test_an_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="valid: auto, bar, plain, quiet"):
        configure("loud")


def run_cli(*args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def mission_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("progress") / "mission.yaml"
    data = talos_mission(
        "progress-test", robot=talos_robot(initial=None), dt=0.02, tasks=[grip_task(gain=4.0)]
    )
    path.write_text(yaml.safe_dump(data))
    return path


def test_baseline_prints_plain_progress_lines_off_a_terminal(mission_file, tmp_path):
    code, out, err = run_cli("baseline", mission_file, "--out", tmp_path)
    assert code == EXIT_OK, err
    assert "\r" not in out
    lines = out.splitlines()
    assert any(line.startswith("baseline: 1/1 tasks, done") for line in lines), out
    assert any(line.startswith("simulate: ") and ", done" in line for line in lines), out
    assert any(line.startswith("sotseq baseline: done") for line in lines), out
    assert len(lines) < 20  # one line per stage, not one per step


def test_quiet_keeps_the_results_and_drops_the_progress(mission_file, tmp_path):
    code, out, err = run_cli("baseline", mission_file, "--out", tmp_path, "--quiet")
    assert code == EXIT_OK, err
    assert "baseline: duration" in out
    assert "done" not in out and "tasks" not in out


def test_plain_lines_thin_out_on_long_runs():
    out, clock = io.StringIO(), Clock()
    with progress(1000.0, "simulate", "s", stream=out, clock=clock) as bar:
        for k in range(1, 301):  # one update a second for 300 s
            clock.now += 1.0
            bar.update(float(k))
    lines = out.getvalue().splitlines()
    # at most one line every max(5 s, elapsed / 10): 5, 10, ..., 55, 61, 68, ...
    assert 20 <= len(lines) <= 40
    stamps = [float(line.rsplit("[", 1)[1].rstrip(" s]")) for line in lines[:-1]]
    gaps = [b - a for a, b in zip([0.0, *stamps], stamps, strict=False)]
    assert all(g >= max(5.0, 0.1 * s) - 1e-9 for g, s in zip(gaps, stamps, strict=True))
