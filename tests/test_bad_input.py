"""Bad input of every class the review found: exit 2 and one line naming the field.

Each case was first reproduced on main (5129c50): a traceback (OverflowError,
RecursionError, UnicodeDecodeError, TypeError), a hang, or a mission accepted with a
non-finite number. Validation only: nothing here simulates.
"""

from __future__ import annotations

import copy
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from sotseq import limits
from sotseq.cli.main import main
from sotseq.errors import ScheduleError
from sotseq.mission.model import mission_from_dict
from sotseq.schedule.model import load_schedule, mission_schedule, schedule_to_dict

NAN, INF, HUGE = float("nan"), float("inf"), 10**400


def run(argv, capsys) -> tuple[int, list[str]]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err.strip().splitlines()


def validate(tmp_path: Path, data, capsys) -> tuple[int, list[str]]:
    path = tmp_path / "m.yaml"
    path.write_bytes(data if isinstance(data, bytes) else yaml.safe_dump(data).encode())
    return run(["validate", path], capsys)


def task(d: dict, name: str) -> dict:
    return next(t for t in d["tasks"] if t["name"] == name)


# (label, edit of the UR5 scene mission, text every error line of the case must hold)
EDITS = [
    ("huge int dt", lambda d: d.update(dt=HUGE), "mission.dt: must be a number"),
    ("huge int target", lambda d: task(d, "a").update(target=[HUGE]), "task 'a'.target"),
    ("huge int margin", lambda d: d["constraints"]["collisions"][0].update(margin=HUGE), "margin"),
    (
        "unknown self-collision link",
        lambda d: d["constraints"]["collisions"].append(
            {"robot": ["wrist_3_link"], "robot_other": ["base_lnk"]}
        ),
        "constraints.collisions[1].robot_other: link without collision geometry",
    ),
    (
        "self-collision links as a number",
        lambda d: d["constraints"]["collisions"].append(
            {"robot": ["wrist_3_link"], "robot_other": 3}
        ),
        "constraints.collisions[1].robot_other: must be a name or a list of names",
    ),
    (
        "object and robot_other both",
        lambda d: d["constraints"]["collisions"][0].update(robot_other=["base_link"]),
        "constraints.collisions[0]: give exactly one of 'object'",
    ),
    (
        "adjacent links only",
        lambda d: d["constraints"]["collisions"].append(
            {"robot": ["forearm_link"], "robot_other": ["upper_arm_link", "wrist_1_link"]}
        ),
        "constraints.collisions[1].robot_other: no pair to check",
    ),
    ("NaN joint target", lambda d: task(d, "a").update(target=[NAN]), "task 'a'.target"),
    (
        "inf position target",
        lambda d: task(d, "reach")["target"].update(position=[INF, 0, 0]),
        "task 'reach'.target.position",
    ),
    (
        "NaN object pose",
        lambda d: d["objects"][0]["pose"].update(position=[NAN, 0, 0]),
        "object 'box'.pose.position",
    ),
    (
        "inf object rpy",
        lambda d: d["objects"][0]["pose"].update(rpy=[0, -INF, 0]),
        "object 'box'.pose.rpy",
    ),
    (
        "NaN shape size",
        lambda d: d["objects"][0].update(shape={"box": [NAN, 0.1, 0.1]}),
        "object 'box'.shape.box",
    ),
    (
        "NaN sphere radius",
        lambda d: d["objects"].append({"name": "s", "shape": {"sphere": NAN}}),
        "object 's'.shape.sphere",
    ),
    (
        "NaN base pose",
        lambda d: d["robot"].update(base={"position": [0, NAN, 0]}),
        "robot.base.position",
    ),
    (
        "NaN gaze point",
        lambda d: task(d, "look")["target"].update(point=[NAN, 0, 1]),
        "task 'look'.target.point",
    ),
    ("inf gaze axis", lambda d: task(d, "look").update(axis=[INF, 0, 0]), "task 'look'.axis"),
    (
        "NaN hinge axis",
        lambda d: d["objects"][0].update(hinge={"axis": [NAN, 0, 1], "point": [0, 0, 0]}),
        "object 'box'.hinge.axis",
    ),
    ("NaN colour", lambda d: d["objects"][0].update(color=[NAN, 0, 0, 1]), "object 'box'.color"),
    (
        "colour above 1",
        lambda d: d["objects"][0].update(color=[1.5, 0, 0, 1]),
        "object 'box'.color: RGBA values must be in [0, 1]",
    ),
    (
        "NaN sub-frame",
        lambda d: d["objects"][0].update(frames={"top": {"rpy": [NAN, 0, 0]}}),
        "object 'box'.frames.top.rpy",
    ),
    (
        "initial outside the limits",
        lambda d: d["robot"].update(initial={"elbow_joint": 7.0}),
        "robot.initial.elbow_joint: 7.0 is outside the joint limits",
    ),
    (
        "a joint twice",
        lambda d: task(d, "a").update(joints=["elbow_joint", "elbow_joint"], target=[0, 0]),
        "joint named more than once: elbow_joint",
    ),
    (
        "huge gain",
        lambda d: task(d, "a").update(gain={"lambda_i": 1.0, "lambda_f": 1e5}),
        "task 'a'.gain.lambda_f: 100000 exceeds 1/dt",
    ),
    (
        "list as relation type",
        lambda d: d["relations"][0].update(type=["end-begin"]),
        "relations[0].type: unknown relation type",
    ),
    (
        "mapping as object parent",
        lambda d: d["objects"][0].update(parent={"a": 1}),
        "object 'box'.parent: must be an object name",
    ),
    ("number as package_dirs", lambda d: d["robot"].update(package_dirs=3), "robot.package_dirs"),
    (
        "numbers in package_dirs",
        lambda d: d["robot"].update(package_dirs=[3]),
        "robot.package_dirs",
    ),
    (
        "every joint locked",
        lambda d: (
            d["robot"].update(locked_joints=UR5_JOINTS),
            d.update(tasks=[d["tasks"][0]]),
            d.pop("relations"),
        ),
        "robot.locked_joints: every joint is locked: 0 degrees of freedom",
    ),
]
UR5_JOINTS = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]


@pytest.mark.parametrize(("label", "edit", "expected"), EDITS, ids=[e[0] for e in EDITS])
def test_each_bad_value_exits_2_with_one_line_naming_the_field(
    ur5_scene_mission, tmp_path, capsys, label, edit, expected
):
    data = copy.deepcopy(ur5_scene_mission)
    edit(data)
    code, lines = validate(tmp_path, data, capsys)
    assert code == 2, label
    assert any(expected in line for line in lines), lines
    assert all(line.startswith("sotseq: error: ") for line in lines)


def test_the_unedited_scene_mission_is_valid(ur5_scene_mission, tmp_path, capsys):
    assert validate(tmp_path, ur5_scene_mission, capsys)[0] == 0


def _text(ur5_scene_mission) -> str:
    return yaml.safe_dump(ur5_scene_mission)


@pytest.mark.parametrize(
    ("label", "content", "expected"),
    [
        ("deep nesting", b"a: " + b"[" * 5000 + b"]" * 5000, "nested deeper than 64 levels"),
        ("deep mapping", b"a: " + b"{a: " * 3000 + b"1" + b"}" * 3000, "nested deeper"),
        ("latin-1", "name: caf\xe9\n".encode("latin-1"), "not UTF-8 text (byte 0xe9 at offset 9)"),
        ("binary", bytes(range(256)) * 8, "not UTF-8 text"),
        ("UTF-16", "name: a\n".encode("utf-16"), "UTF-16 text; save it as UTF-8"),
        ("5000-digit integer", b"dt: " + b"9" * 5000 + b"\n", "malformed YAML"),
        (
            "duplicate key",
            b"name: a\ndt: 0.01\ndt: 0.02\n",
            "duplicate key 'dt' (first given on line 2)",
        ),
    ],
)
def test_malformed_files_exit_2_with_one_line(tmp_path, capsys, label, content, expected):
    code, lines = validate(tmp_path, content, capsys)
    assert code == 2 and len(lines) == 1 and expected in lines[0], (label, lines)


def test_an_alias_bomb_is_refused_before_it_is_expanded(tmp_path, capsys):
    # nine levels of nine aliases: 387 million strings once expanded (a hang on main)
    levels = "abcdefghij"
    text = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in itertools.pairwise(levels)
    )
    code, lines = validate(tmp_path, (text + "name: *j\n").encode(), capsys)
    assert code == 2 and len(lines) == 1
    assert f"more than {limits.MAX_NODES} values once aliases are expanded" in lines[0]


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(limits, "MAX_FILE_BYTES", 1000)
    code, lines = validate(tmp_path, b"# " + b"x" * 2000 + b"\n", capsys)
    assert code == 2 and len(lines) == 1 and "larger than the limit of 1000 bytes" in lines[0]


# -- schedule files ----------------------------------------------------------------------


@pytest.fixture()
def scheduled(ur5_scene_mission, tmp_path):
    """The UR5 mission built, and its own schedule as schedule.json text."""
    mission = mission_from_dict(ur5_scene_mission)
    good = schedule_to_dict(mission, mission_schedule(mission))
    return mission, good


def _edit_schedule(good, fn):
    d = copy.deepcopy(good)
    fn(d)
    return json.dumps(d).encode()


SCHEDULES = [
    ("binary", lambda g: bytes(range(256)) * 4, "not UTF-8 text"),
    ("UTF-16", lambda g: json.dumps(g).encode("utf-16"), "UTF-16 text"),
    (
        "a list as task name",
        lambda g: _edit_schedule(g, lambda d: d["tasks"][0].update(name=["a"])),
        "tasks[0] must be an object with a 'name' string",
    ),
    (
        "NaN time",
        lambda g: json.dumps(g).replace('"entry": 0.0', '"entry": NaN', 1).encode(),
        "NaN is not a number",
    ),
    (
        "inf time",
        lambda g: json.dumps(g).replace('"entry": 0.0', '"entry": -Infinity', 1).encode(),
        "-Infinity is not a number",
    ),
    (
        "1e400 time",
        lambda g: json.dumps(g).replace('"entry": 0.0', '"entry": 1e400', 1).encode(),
        "field 'entry' must be a number, finite",
    ),
    (
        "huge integer",
        lambda g: json.dumps(g).replace('"entry": 0.0', '"entry": ' + "9" * 400, 1).encode(),
        "field 'entry' must be a number, finite",
    ),
    (
        "another mission's",
        lambda g: _edit_schedule(g, lambda d: d.update(mission="talos-fridge")),
        "a schedule of mission 'talos-fridge', not of 'ur5-scene'",
    ),
    (
        "a task listed twice",
        lambda g: _edit_schedule(g, lambda d: d["tasks"].append(d["tasks"][0])),
        "listed twice",
    ),
    (
        "duplicate key",
        lambda g: json.dumps(g).replace('"mission"', '"end": 3, "mission"', 1).encode(),
        "duplicate key 'end'",
    ),
    ("deep nesting", lambda g: b"[" * 100000 + b"]" * 100000, "malformed JSON"),
]


@pytest.mark.parametrize(("label", "make", "expected"), SCHEDULES, ids=[s[0] for s in SCHEDULES])
def test_each_bad_schedule_file_is_one_schedule_error(scheduled, tmp_path, label, make, expected):
    mission, good = scheduled
    path = tmp_path / "s.json"
    path.write_bytes(make(good))
    with pytest.raises(ScheduleError) as info:
        load_schedule(mission, path)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_a_removal_that_would_need_too_many_points_is_refused_before_allocating(
    scheduled, tmp_path
):
    mission, good = scheduled
    path = tmp_path / "s.json"
    # 1e5 s at dt = 0.01 s: 1e7 points, over the limit (1e9 s tried to allocate 1.46 TiB)
    path.write_bytes(_edit_schedule(good, lambda d: d["tasks"][-1].update(removal=1e5)))
    with pytest.raises(ScheduleError, match=r"task 'look' field 'removal': a run of 100000 s"):
        load_schedule(mission, path)
    path.write_bytes(_edit_schedule(good, lambda d: d["tasks"][-1].update(removal=1e9)))
    with pytest.raises(ScheduleError, match="field 'removal' must be a number, finite"):
        load_schedule(mission, path)


# -- command-line options ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["simulate", "M", "--out", ""], "argument --out: must name a folder"),
        (
            ["optimize", "M", "--out", "o", "--workers", "0"],
            "argument --workers: must be an integer >= 1",
        ),
        (["optimize", "M", "--out", "o", "--workers", "-1"], "argument --workers"),
        (["demo", "--workers", "0"], "argument --workers"),
        (
            ["simulate", "M", "--out", "o", "--dt", "nan"],
            "argument --dt: must be a finite number > 0",
        ),
        (["simulate", "M", "--out", "o", "--dt", "inf"], "argument --dt"),
        (["baseline", "M", "--out", "o", "--dt", "-1"], "argument --dt"),
        (
            ["optimize", "M", "--out", "o", "--margin", "nan"],
            "argument --margin: must be a number in [0, 1)",
        ),
        (["optimize", "M", "--out", "o", "--margin", "inf"], "argument --margin"),
        (
            ["optimize", "M", "--out", "o", "--method", "x"],
            "choose from 'search', 'slsqp', 'trust-constr'",
        ),
        (["optimize", "M", "--out", "o", "--max-iter", "0"], "argument --max-iter"),
        (
            ["optimize", "M", "--out", "o", "--time-limit", "0"],
            "argument --time-limit: must be a finite number > 0",
        ),
        (["optimize", "M", "--out", "o", "--time-limit", "soon"], "argument --time-limit"),
        (["demo", "--time-limit", "-5"], "argument --time-limit: must be a finite number > 0"),
    ],
)
def test_bad_options_exit_2_with_one_line_naming_the_option(tmp_path, capsys, args, expected):
    code, lines = run(args, capsys)
    assert code == 2 and len(lines) == 1 and expected in lines[0], lines
    assert not (tmp_path / "o").exists()


def test_a_tiny_dt_is_refused_by_the_point_limit_before_simulating(
    ur5_scene_mission, tmp_path, capsys
):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(ur5_scene_mission))
    for command in ("simulate", "baseline"):
        code, lines = run([command, path, "--dt", "1e-300", "--out", tmp_path / "o"], capsys)
        assert code == 2 and len(lines) == 1
        assert "--dt: a run of" in lines[0] and f"limit of {limits.MAX_POINTS}" in lines[0]
    assert not (tmp_path / "o").exists()


def test_a_closed_pipe_stops_validate_quietly_with_status_141(ur5_scene_mission, tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(ur5_scene_mission))
    import os

    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line is written (`| head -0`)
    proc = subprocess.run(
        [sys.executable, "-m", "sotseq.cli", "validate", str(path)],
        stdout=write,
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
        check=False,
    )
    os.close(write)
    assert proc.returncode == 141 and proc.stderr == ""


def test_accepted_numbers_are_all_finite(ur5_scene_mission):
    m = mission_from_dict(ur5_scene_mission)
    assert np.all(np.isfinite(m.q0))
    for o in m.objects:
        assert np.all(np.isfinite(o.pose.homogeneous)) and np.all(np.isfinite(o.size))
