"""report.html in a real headless browser, offline: no console error, the time cursor
moves the robot and the cursor lines, hovering a Gantt bar names its task.

Needs Chromium (Debian: ``apt-get install -y chromium``); skipped without it unless
``SOTSEQ_REQUIRE_BROWSER=1``, in which case a missing browser is an error. Set
``SOTSEQ_CHROMIUM`` to use another Chromium / Chrome binary. Drives the browser through
the DevTools protocol (:mod:`sotseq.outputs.browser`).
"""

from __future__ import annotations

import io

import numpy as np
import pytest
import yaml
from matplotlib.image import imread
from support import mission_dict

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import evaluate_constraints
from sotseq.mission.model import load_mission
from sotseq.outputs.browser import Chromium
from sotseq.outputs.run import write_run
from sotseq.schedule.model import mission_schedule
from sotseq.simulation.reference import simulate

pytestmark = pytest.mark.slow  # a headless browser


@pytest.fixture(scope="module")
def page(chromium, tmp_path_factory):
    folder = tmp_path_factory.mktemp("report-browser")
    path = folder / "mission.yaml"
    path.write_text(yaml.safe_dump(mission_dict(), sort_keys=False))
    mission = load_mission(path)
    result = simulate(mission, mission_schedule(mission))
    constraints = evaluate_constraints(mission, result, FastCollisionModel(mission))
    out = write_run(folder / "run", mission, result, constraints)
    with Chromium(chromium, width=1400, height=1000, timeout=120) as browser:
        browser.open((out / "report.html").resolve().as_uri())
        browser.wait_for("document.body.dataset.reportReady === '1'")
        browser.wait_for("document.body.dataset.replayReady === '1'")
        yield browser


def _rect(page, selector: str) -> dict[str, float]:
    rect = page.evaluate(
        f"(() => {{ const r = document.querySelector({selector!r}).getBoundingClientRect();"
        " return {x: r.x, y: r.y, width: r.width, height: r.height}; })()"
    )
    assert rect is not None and rect["width"] > 0 and rect["height"] > 0, selector
    return rect


def _drag_cursor(page, fraction: float) -> float:
    """Drag the time cursor's thumb to ``fraction`` of the track; returns its time."""
    r = _rect(page, "#cursor")
    now = float(
        page.evaluate("document.body.dataset.cursor / document.getElementById('cursor').max")
    )

    def thumb(f: float) -> tuple[float, float]:  # the thumb is about 16 px wide
        return r["x"] + 8 + f * (r["width"] - 16), r["y"] + r["height"] / 2

    page.drag(thumb(now), thumb(fraction))
    t = float(page.evaluate("document.body.dataset.cursor"))
    page.wait_for(f"Math.abs(Number(document.body.dataset.replayTime) - {t}) < 1e-9", 60)
    return t


def _replay_shot(page) -> np.ndarray:
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    image = imread(io.BytesIO(page.screenshot(_rect(page, "#replay"))))
    return np.asarray(image[..., :3], dtype=float)


def _cursor_x(page) -> list[float]:
    return page.evaluate(
        "Array.from(document.querySelectorAll('.cursor-line'))"
        ".map(l => Number(l.getAttribute('x1')))"
    )


def test_loads_offline_without_console_error(page):
    assert page.evaluate("document.querySelectorAll('#gantt .bar').length") == 2
    assert page.evaluate("document.querySelectorAll('#errors path[data-task]').length") == 2
    assert page.evaluate("document.querySelectorAll('#constraints tr').length") > 10
    assert page.errors == []


def test_cursor_moves_robot_and_chart_lines(page):
    t0 = _drag_cursor(page, 0.0)
    start, lines0 = _replay_shot(page), _cursor_x(page)
    t1 = _drag_cursor(page, 0.9)
    end, lines1 = _replay_shot(page), _cursor_x(page)
    assert t0 == pytest.approx(0.0, abs=0.02)
    assert t1 > 1.0
    assert start.std() > 0.05, "blank replay (WebGL did not render?)"
    changed = np.abs(start - end).max(axis=2) > 0.1
    assert changed.mean() > 0.003, "the robot did not move with the cursor"
    # back at the first time, the same picture: what changed was the robot's motion
    _drag_cursor(page, 0.0)
    again = _replay_shot(page)
    assert (np.abs(start - again).max(axis=2) > 0.1).mean() < 0.1 * changed.mean()
    # one line per chart (the Gantt chart and each error panel), all at the cursor
    assert len(lines0) == 3
    assert np.ptp(lines0) < 1e-6 and np.ptp(lines1) < 1e-6
    assert lines1[0] > lines0[0] + 100
    assert page.errors == []


def test_hovering_a_bar_names_its_task(page):
    for task in ("grip", "reach"):
        r = _rect(page, f'#gantt .bar[data-task="{task}"]')
        page.mouse("mouseMoved", r["x"] + r["width"] / 2, r["y"] + r["height"] / 2)
        page.wait_for("!document.getElementById('tooltip').hidden", 10)
        text = page.evaluate("document.getElementById('tooltip').textContent")
        assert text.startswith(task)
        for item in ("tI (entry)", "tR (regulated)", "tF (removal)", "λI, λF, β", "binding"):
            assert item in text
    # away from the bars the tooltip goes
    page.mouse("mouseMoved", 5, 5)
    page.wait_for("document.getElementById('tooltip').hidden", 10)
    assert page.errors == []
