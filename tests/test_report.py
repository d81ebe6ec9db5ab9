"""report.html without a browser: the data it draws, the binding constraints, offline."""

from __future__ import annotations

import html
import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from support import mission_dict

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import evaluate_constraints
from sotseq.mission.model import load_mission
from sotseq.outputs.report import MAX_CURVE_POINTS, _curve_indices, binding_constraints
from sotseq.outputs.run import write_run
from sotseq.schedule.model import mission_schedule
from sotseq.simulation.reference import simulate


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report")
    path = folder / "mission.yaml"
    path.write_text(yaml.safe_dump(mission_dict(), sort_keys=False))
    mission = load_mission(path)
    result = simulate(mission, mission_schedule(mission))
    constraints = evaluate_constraints(mission, result, FastCollisionModel(mission))
    out = write_run(folder / "run", mission, result, constraints)
    return SimpleNamespace(mission=mission, result=result, constraints=constraints, out=out)


def page_data(page: str) -> dict:
    found = re.search(r'<script type="application/json" id="sotseq-data">(.*?)</script>', page)
    assert found, "no data in the page"
    return json.loads(found.group(1))


def test_binding_constraints(run):
    by_name = {c.name: c for c in run.constraints}
    binding = binding_constraints(run.mission, run.constraints, run.result.dt)
    # grip's arm is too fast while grip is in the stack: the violated one is binding
    assert not by_name["velocity_limits@grip"].holds
    assert binding["grip"].name == "velocity_limits@grip"
    assert not binding["grip"].holds
    # every constraint of reach holds; its removal is at tEnd (g = 0), the others are < 0
    assert by_name["velocity_limits@reach"].holds
    assert binding["reach"].name == "removal_before_end:reach"
    assert binding["reach"].value == pytest.approx(0.0, abs=1e-12)


def test_page_holds_the_run(run):
    page = (run.out / "report.html").read_text(encoding="utf-8")
    data = page_data(page)
    schedule = json.loads((run.out / "schedule.json").read_text())
    report = json.loads((run.out / "report.json").read_text())
    assert data["duration"] == pytest.approx(report["duration"], abs=1e-12)
    assert [t["name"] for t in data["tasks"]] == run.mission.task_names
    for task, row in zip(data["tasks"], schedule["tasks"], strict=True):
        assert task["tI"] == pytest.approx(row["entry"], abs=1e-12)
        assert task["tF"] == pytest.approx(row["removal"], abs=1e-12)
        assert task["tR"] == pytest.approx(row["regulation"], abs=1e-12)
        for key in ("lambda_i", "lambda_f", "beta"):
            assert task[key] == pytest.approx(row[key], abs=1e-12)
    assert [c["name"] for c in data["constraints"]] == [
        c["name"] for c in report["constraints"]["values"]
    ]
    assert {"duration", "points", "constraints holding", "violated"} <= {
        row[0] for row in data["summary"]
    }
    # the curves: the run's error norms, nothing where the task is out of the stack
    t = np.array(data["curves"]["t"])
    np.testing.assert_allclose(t, run.result.t, atol=1e-6)
    for k in range(len(run.mission.tasks)):
        curve = data["curves"]["errors"][k]
        active = run.result.active[:, k]
        assert all((v is None) == (not a) for v, a in zip(curve, active, strict=True))
        shown = np.array([v for v in curve if v is not None])
        np.testing.assert_allclose(shown, run.result.errors[active, k], rtol=1e-3)
    # a relative link to the mission file
    assert data["mission_file"]["href"] == "../mission.yaml"


def test_page_is_self_contained(run):
    page = (run.out / "report.html").read_text(encoding="utf-8")
    outer = re.sub(r'srcdoc="[^"]*"', 'srcdoc=""', page)
    assert "<iframe" in outer
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", outer), "a network link"
    assert "<link" not in outer
    srcdoc = html.unescape(re.search(r'srcdoc="([^"]*)"', page).group(1))
    assert srcdoc.startswith("<!DOCTYPE html>") or srcdoc.lstrip().startswith("<")
    assert "sotseqCommand(" in srcdoc  # MeshCat's scene, inlined
    assert 'message.sotseq !== "seek"' in srcdoc  # the replay obeys the report's cursor
    assert not re.search(r"""<script[^>]+src\s*=\s*["']?https?:""", srcdoc)


def test_curves_are_decimated_keeping_events():
    n = 20_000
    result = SimpleNamespace(
        t=np.linspace(0.0, 100.0, n),
        entry_index=np.array([0, 7_001, 13_333]),
        removal_index=np.array([9_999, 19_999, 15_002]),
    )
    keep = _curve_indices(result, MAX_CURVE_POINTS)
    assert keep.size <= MAX_CURVE_POINTS + 12
    assert np.all(np.diff(keep) > 0)
    for p in (7_001, 7_000, 13_333, 13_332, 9_999, 15_002, 15_001, 0, n - 1):
        assert p in keep


def test_page_without_mission_file_or_replay(run, tmp_path):
    from dataclasses import replace

    from sotseq.outputs.report import write_report_html

    mission = replace(run.mission, source=None)
    report = json.loads((run.out / "report.json").read_text())
    page = write_report_html(tmp_path, mission, run.result, run.constraints, report)
    text = page.read_text(encoding="utf-8")
    assert page == tmp_path / "report.html"
    assert page_data(text)["mission_file"] is None
    assert "<iframe" not in text and "no 3D replay for this run" in text
    assert [p.name for p in tmp_path.iterdir()] == ["report.html"]  # no temporary file


def test_replay_html_is_the_page_the_report_embeds(run, tmp_path):
    """``write_run(replay=True)`` builds the MeshCat page once for both files."""
    mission, result, constraints = run.mission, run.result, run.constraints
    out = write_run(tmp_path / "with_replay", mission, result, constraints, replay=True)
    replay = (out / "replay.html").read_text(encoding="utf-8")
    report = (out / "report.html").read_text(encoding="utf-8")
    embedded = re.search(r'<iframe id="replay" title="3D replay" srcdoc="([^"]*)"', report)
    assert embedded and "<html" in replay.lower()
    assert html.unescape(embedded.group(1)) == replay
    assert not (run.out / "replay.html").exists()  # not asked: not written
