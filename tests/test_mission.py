"""Mission files: a valid mission is built as written; every problem gets its own line.

Each validation case states where the problem is (task name, field) and what is valid.
"""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
import yaml
from support import LEGS, ROOT, grip_task, reach_task, talos_mission, talos_robot

from sotseq.errors import MissionError
from sotseq.mission.model import RELATION_TYPES, load_mission, mission_from_dict


def base_mission() -> dict:
    """A small valid Talos mission: a gripper, a reach, a door and a can."""
    return talos_mission(
        "unit",
        robot=talos_robot({"arm_left_4_joint": -0.6}),
        objects=[
            {
                "name": "table",
                "shape": {"box": [0.6, 1.2, 0.05]},
                "pose": {"position": [0.6, 0, 0.7]},
            },
            {
                "name": "door",
                "shape": {"box": [0.02, 0.4, 0.6]},
                "pose": {"position": [0.14, -0.2, 0.8]},
                "hinge": {"axis": [0, 0, 1], "point": [0.14, 0.0, 0.8], "range": [-1.5, 1.5]},
                "attach": {"frame": "gripper_right_base_link", "from": "open_door.entry"},
            },
            {
                "name": "handle",
                "shape": {"capsule": [0.01, 0.1]},
                "pose": {"position": [0.12, -0.38, 0.8]},
                "parent": "door",
            },
            {
                "name": "can",
                "shape": {"cylinder": [0.03, 0.12]},
                "pose": {"position": [0.5, 0.3, 0.8]},
                "frames": {"grasp": {"position": [0, 0, 0.04]}},
            },
        ],
        tasks=[
            grip_task(gain={"lambda_i": 1.0, "lambda_f": 2.0, "beta": 5.0}),
            reach_task({"frame": "can.grasp"}, gain=2.0),
            {"name": "open_door", "type": "hinge", "object": "door", "target": 0.4},
        ],
        relations=[{"before": "grip", "after": "reach", "type": "regulated-begin"}],
        constraints={
            "joint_limits": True,
            "velocity_limits": 0.8,
        },
    )


COLLISION = {"robot": ["arm_left_7_link"], "object": "table", "margin": 0.01}


def collide(**changes):
    """A change that adds one collision constraint (loading meshes costs ~0.1 s)."""
    return lambda d: d["constraints"].update(collisions=[dict(COLLISION, **changes)])


def problems_of(data: dict) -> list[str]:
    """The problem lines of an invalid mission (fails if it validates)."""
    with pytest.raises(MissionError) as info:
        mission_from_dict(data)
    assert info.value.problems, "a MissionError must carry at least one line"
    return info.value.problems


def edit(fn):
    """A valid mission, changed by ``fn``."""
    data = copy.deepcopy(base_mission())
    fn(data)
    return data


def task(data: dict, name: str) -> dict:
    return next(t for t in data["tasks"] if t["name"] == name)


# -- a valid mission ------------------------------------------------------------------


def test_a_valid_mission_is_built_with_its_fields_and_defaults():
    m = mission_from_dict(edit(collide()))
    assert m.name == "unit"
    assert m.robot.nv == 20 and set(m.robot.locked_joints) == set(LEGS)
    assert m.q0[m.robot.joint_index("arm_left_4_joint")] == -0.6
    assert m.dt == 0.01
    assert m.task_names == ["grip", "reach", "open_door"]
    grip = m.task("grip")
    assert (grip.gain.lambda_i, grip.gain.lambda_f, grip.gain.beta) == (1.0, 2.0, 5.0)
    reach = m.task("reach")
    assert reach.gain.lambda_i == reach.gain.lambda_f == 2.0  # a number: constant gain
    door = m.task("open_door")
    assert door.tolerance == 0.01 and not door.optional  # defaults
    assert door.entry is None and door.removal is None
    assert [r.type for r in m.relations] == ["regulated-begin"]
    assert m.constraints.velocity_scale == 0.8 and m.constraints.joint_limits
    assert m.constraints.collisions[0].objects == ("table",)
    assert m.object("door").hinge is not None
    assert m.object("door").attach.start == ("open_door", "entry")
    assert m.object("door").attach.end is None  # until: end by default
    assert m.object("handle").parent == "door"
    assert set(m.object("can").frames) == {"grasp"}


def test_default_dt_is_5_ms_and_default_constraints_are_on():
    data = base_mission()
    del data["dt"], data["constraints"]
    m = mission_from_dict(data)
    assert m.dt == 0.005
    assert m.constraints.joint_limits and m.constraints.velocity_scale == 1.0
    assert m.constraints.collisions == ()


def test_tasks_are_sorted_by_explicit_priority_highest_first():
    data = base_mission()
    for t, prio in zip(data["tasks"], (2, 0, 1), strict=True):
        t["priority"] = prio
    m = mission_from_dict(data)
    assert m.task_names == ["reach", "open_door", "grip"]
    assert [t.priority for t in m.tasks] == [0, 1, 2]


def test_parameter_count_is_five_per_task_minus_fixed_plus_tend():
    data = base_mission()
    task(data, "grip")["fixed"] = ["beta", "lambda_i"]
    m = mission_from_dict(data)
    assert m.parameter_count == 3 * 5 - 2 + 1


def test_mission_schedule_fields_are_read_when_given():
    data = base_mission()
    task(data, "grip")["schedule"] = {"entry": 0.25, "removal": 1.5}
    m = mission_from_dict(data)
    assert (m.task("grip").entry, m.task("grip").removal) == (0.25, 1.5)


def test_example_mission_in_examples_validates():
    m = load_mission(ROOT / "examples" / "talos_two_hands.yaml")
    assert m.name == "talos-two-hands"
    assert "reach_left" in m.task_names


def test_the_complete_example_of_the_format_documentation_validates():
    """The first YAML block of docs/mission-format.md is a valid mission."""
    text = (ROOT / "docs" / "mission-format.md").read_text(encoding="utf-8")
    block = re.search(r"```yaml\n(.*?)```", text, re.S)
    assert block is not None
    m = mission_from_dict(yaml.safe_load(block.group(1)))
    types = {t.type for t in m.tasks}
    assert "hinge" in types
    assert any(o.hinge is not None and o.attach is not None for o in m.objects)
    assert any(o.parent is not None for o in m.objects)
    assert any(o.frames for o in m.objects)
    assert any(
        isinstance(t.params.get("target"), dict) and "." in str(t.params["target"].get("frame"))
        for t in m.tasks
    )


def test_every_relation_type_is_accepted_with_its_events():
    for rtype, events in RELATION_TYPES.items():
        data = edit(
            lambda d, rtype=rtype: d.update(
                relations=[{"before": "grip", "after": "reach", "type": rtype}]
            )
        )
        m = mission_from_dict(data)
        assert m.relations[0].type == rtype and m.relations[0].events == events


# -- validation: one line per problem, naming where and what is valid -----------------

# (label, change of a valid mission, substrings that its one problem line must hold)
CASES = [
    (
        "missing top-level field",
        lambda d: d.pop("name"),
        ["mission: missing field 'name'"],
    ),
    (
        "missing task field",
        lambda d: task(d, "reach").pop("frame"),
        ["task 'reach': missing field 'frame'"],
    ),
    (
        "unknown top-level field",
        lambda d: d.update(durration=3.0),
        ["mission: unknown field 'durration'", "valid:", "dt", "tasks"],
    ),
    (
        "unknown task field",
        lambda d: task(d, "grip").update(tolerence=0.1),
        ["task 'grip': unknown field 'tolerence'", "valid:", "tolerance"],
    ),
    (
        "unknown gain field",
        lambda d: task(d, "grip")["gain"].update(lambda_x=1.0),
        ["task 'grip'.gain: unknown field 'lambda_x'", "beta, lambda_f, lambda_i"],
    ),
    (
        "unknown robot",
        lambda d: d["robot"].update(model="talso"),
        ["robot.model: unknown robot 'talso'", "valid:", "panda", "talos", "ur5"],
    ),
    (
        "both model and urdf",
        lambda d: d["robot"].update(urdf="x.urdf"),
        ["robot: give exactly one of 'model'", "'urdf'"],
    ),
    (
        "unknown frame of a task",
        lambda d: task(d, "reach").update(frame="gripper_left_base_lnk"),
        ["task 'reach'.frame: unknown frame 'gripper_left_base_lnk'", "valid:", "arm_left_1_link"],
    ),
    (
        "unknown object sub-frame in a target lists that object's frames",
        lambda d: task(d, "reach").update(target={"frame": "can.grsp"}),
        ["task 'reach'.target.frame: unknown frame 'can.grsp'; valid: can.grasp, can"],
    ),
    (
        "unknown attach frame",
        lambda d: d["objects"][1]["attach"].update(frame="right_hand"),
        ["object 'door'.attach.frame: unknown frame 'right_hand'", "valid:"],
    ),
    (
        "unknown joint of a joints task",
        lambda d: task(d, "grip").update(joints=["gripper_lft_joint"]),
        ["task 'grip'.joints: unknown joint 'gripper_lft_joint'", "gripper_left_joint"],
    ),
    (
        "unknown joint in the initial configuration",
        lambda d: d["robot"]["initial"].update(elbow=0.1),
        ["robot.initial: unknown joint 'elbow'", "arm_left_4_joint"],
    ),
    (
        "unknown locked joint",
        lambda d: d["robot"]["locked_joints"].append("knee"),
        ["robot.locked_joints: unknown joint 'knee'", "leg_left_1_joint"],
    ),
    (
        "locked joint value that is not a number",
        lambda d: d["robot"].update(locked_joints={"leg_left_1_joint": "bent"}),
        ["robot.locked_joints.leg_left_1_joint: must be a number, got 'bent'"],
    ),
    (
        "unknown object of a hinge task",
        lambda d: task(d, "open_door").update(object="dor"),
        ["task 'open_door'.object: unknown object 'dor'", "valid: door, can, handle, table"],
    ),
    (
        "hinge task on an object without hinge",
        lambda d: task(d, "open_door").update(object="can"),
        ["task 'open_door'.object: object 'can' needs both a hinge and an attach"],
    ),
    (
        "unknown object of a collision constraint",
        collide(object="tabel"),
        ["constraints.collisions[0].object: unknown object 'tabel'", "valid:", "table"],
    ),
    (
        "unknown parent object",
        lambda d: d["objects"][2].update(parent="dooor"),
        ["object 'handle'.parent: unknown object 'dooor'", "valid:", "door"],
    ),
    (
        "a robot link without collision geometry",
        collide(robot=["base_link_nope"]),
        ["constraints.collisions[0].robot: link without collision geometry", "base_link_nope"],
    ),
    (
        "joints target of the wrong length",
        lambda d: task(d, "grip").update(target=[-0.5, 0.1]),
        ["task 'grip'.target: must have 1 numbers, got 2"],
    ),
    (
        "position target with two coordinates",
        lambda d: task(d, "reach").update(target={"position": [0.4, 0.3]}),
        ["task 'reach'.target.position: must have 3 numbers, got 2"],
    ),
    (
        "position target with a field of another shape",
        lambda d: task(d, "reach").update(target={"position": [0.4, 0.3, 0.9], "rpy": [0, 0, 0]}),
        ["task 'reach'.target: unknown field 'rpy'; valid: position"],
    ),
    (
        "hinge target that is not a number",
        lambda d: task(d, "open_door").update(target=[1.4]),
        ["task 'open_door'.target: must be a number, got [1.4]"],
    ),
    (
        "zero tolerance",
        lambda d: task(d, "grip").update(tolerance=0),
        ["task 'grip'.tolerance: must be > 0, got 0"],
    ),
    (
        "negative tolerance",
        lambda d: task(d, "reach").update(tolerance=-0.01),
        ["task 'reach'.tolerance: must be > 0, got -0.01"],
    ),
    ("zero dt", lambda d: d.update(dt=0), ["mission.dt: must be > 0, got 0"]),
    ("negative dt", lambda d: d.update(dt=-0.005), ["mission.dt: must be > 0, got -0.005"]),
    (
        "lambda_i above lambda_f",
        lambda d: task(d, "grip").update(gain={"lambda_i": 3.0, "lambda_f": 1.0}),
        ["task 'grip'.gain: lambda_i (3.0) must not exceed lambda_f (1.0)", "(8c)"],
    ),
    (
        "non-positive gain",
        lambda d: task(d, "grip").update(gain={"lambda_i": 0.0, "lambda_f": 1.0}),
        ["task 'grip'.gain.lambda_i: must be > 0, got 0.0"],
    ),
    (
        "unknown task type",
        lambda d: task(d, "grip").update(type="joint"),
        ["task 'grip'.type: unknown task type 'joint'", "valid: joints, posture, position"],
    ),
    (
        "unknown relation type",
        lambda d: d["relations"][0].update(type="end-start"),
        ["relations[0].type: unknown relation type 'end-start'", "valid: begin-begin, "],
    ),
    (
        "relation naming an unknown task",
        lambda d: d["relations"][0].update(after="rech"),
        ["relations[0].after: unknown task 'rech'; valid: reach, grip, open_door"],
    ),
    (
        "relation of a task with itself",
        lambda d: d["relations"][0].update(after="grip"),
        ["relations[0]: a relation links two different tasks"],
    ),
    (
        "relation missing its type",
        lambda d: d["relations"][0].pop("type"),
        ["relations[0]: missing field 'type'"],
    ),
    (
        "removal before entry in the initial schedule",
        lambda d: task(d, "grip").update(schedule={"entry": 2.0, "removal": 1.0}),
        ["task 'grip'.schedule: removal (1.0) must come after entry (2.0)", "(8a)"],
    ),
    (
        "duplicate task name",
        lambda d: d["tasks"].append(dict(task(d, "grip"), priority=7)),
        ["task 'grip': duplicate task name"],
    ),
    (
        "shared priority",
        lambda d: task(d, "reach").update(priority=0),
        ["tasks: tasks grip, reach share a priority"],
    ),
    (
        "unknown fixed parameter",
        lambda d: task(d, "grip").update(fixed=["gain"]),
        ["task 'grip'.fixed: must be a list among: entry, removal, lambda_i"],
    ),
    (
        "unknown object shape",
        lambda d: d["objects"][0].update(shape={"cube": 0.1}),
        ["object 'table'.shape: unknown shape 'cube'; valid: box, sphere, capsule, cylinder"],
    ),
    (
        "non-positive object size",
        lambda d: d["objects"][0].update(shape={"box": [0.6, 0.0, 0.05]}),
        ["object 'table'.shape.box: sizes must be > 0"],
    ),
    (
        "zero hinge axis",
        lambda d: d["objects"][1]["hinge"].update(axis=[0, 0, 0]),
        ["object 'door'.hinge.axis: must be non-zero"],
    ),
    (
        "empty hinge range",
        lambda d: d["objects"][1]["hinge"].update(range=[1.0, -1.0]),
        ["object 'door'.hinge.range: must be [min, max] with min < max"],
    ),
    (
        "attach event of an unknown task",
        lambda d: d["objects"][1]["attach"].update(until="close.removal"),
        ["object 'door'.attach: unknown task 'close'; valid: grip, open_door, reach"],
    ),
    (
        "attach event of an unknown kind",
        lambda d: d["objects"][1]["attach"].update(**{"from": "grip.start"}),
        ["object 'door'.attach.from: unknown event 'start'; valid: entry, regulated, removal"],
    ),
    (
        "a child object with its own hinge",
        lambda d: d["objects"][2].update(hinge={"axis": [0, 0, 1], "point": [0, 0, 0]}),
        ["object 'handle': an object with a parent moves with it"],
    ),
    (
        "object color that is not a list",
        lambda d: d["objects"][0].update(color=5),
        ["object 'table'.color: must be a list of 4 numbers, got 5"],
    ),
    (
        "collisions that are not a list",
        lambda d: d["constraints"].update(collisions=5),
        ["constraints.collisions: must be a list"],
    ),
    (
        "velocity limit scale out of (0, 1]",
        lambda d: d["constraints"].update(velocity_limits=1.5),
        ["constraints.velocity_limits: must be true, false or a number in (0, 1], got 1.5"],
    ),
    (
        "negative collision margin",
        collide(margin=-0.1),
        ["constraints.collisions[0].margin: must be >= 0, got -0.1"],
    ),
    (
        "end-begin cycle: a before b before a",
        lambda d: d.update(
            relations=[
                {"before": "grip", "after": "reach", "type": "end-begin"},
                {"before": "reach", "after": "grip", "type": "end-begin"},
            ]
        ),
        ["relations: cannot all hold", "grip, reach", "end before it begins"],
    ),
    (
        "begin-begin then end-begin back: a enters first but after b ends",
        lambda d: d.update(
            relations=[
                {"before": "grip", "after": "reach", "type": "begin-begin"},
                {"before": "reach", "after": "grip", "type": "end-begin"},
            ]
        ),
        ["relations: cannot all hold", "grip, reach"],
    ),
    (
        "regulated-begin cycle through three tasks with an end-begin",
        lambda d: d.update(
            relations=[
                {"before": "grip", "after": "reach", "type": "regulated-begin"},
                {"before": "reach", "after": "open_door", "type": "regulated-begin"},
                {"before": "open_door", "after": "grip", "type": "end-begin"},
            ]
        ),
        ["relations: cannot all hold", "grip, open_door, reach"],
    ),
    (
        "cycle of object parents",
        lambda d: d["objects"][1].update(parent="handle", hinge=None, attach=None),
        ["object 'door'.parent: parents form a cycle (door -> handle -> door)"],
    ),
]


@pytest.mark.parametrize(("label", "change", "expected"), CASES, ids=[c[0] for c in CASES])
def test_each_validation_problem_gets_one_line_saying_where_and_what_is_valid(
    label, change, expected
):
    lines = problems_of(edit(change))
    matching = [line for line in lines if all(s in line for s in expected)]
    assert matching, f"{label}: no line holds {expected}; got {lines}"
    assert all("\n" not in line for line in lines)
    if label == "cycle of object parents":  # one line per member, plus the door's hinge task
        assert len(lines) == 3
    else:  # one problem, one line: no cascade of follow-up lines
        assert lines == matching and len(lines) == 1, lines


def test_begin_begin_cycle_is_reported_as_not_expressible_with_relative_delays():
    """tI_a <= tI_b <= tI_a holds (both enter together) but eq. (12) needs an order."""
    lines = problems_of(
        edit(
            lambda d: d.update(
                relations=[
                    {"before": "grip", "after": "reach", "type": "begin-begin"},
                    {"before": "reach", "after": "grip", "type": "begin-begin"},
                ]
            )
        )
    )
    assert len(lines) == 1 and "eq. (12)" in lines[0] and "grip, reach" in lines[0]


def test_relations_that_can_hold_together_are_not_reported():
    """a regulated-begin b, and b end-end a: a is regulated, b runs, both end: no cycle."""
    data = edit(
        lambda d: d.update(
            relations=[
                {"before": "grip", "after": "reach", "type": "regulated-begin"},
                {"before": "reach", "after": "grip", "type": "end-end"},
                {"before": "grip", "after": "open_door", "type": "regulated-end"},
                {"before": "reach", "after": "open_door", "type": "begin-begin"},
            ]
        )
    )
    assert len(mission_from_dict(data).relations) == 4


def test_several_problems_are_reported_together_in_one_mission_error():
    def change(d):
        d["dt"] = 0
        task(d, "grip")["tolerance"] = -1
        task(d, "reach")["frame"] = "nowhere"
        d["relations"][0]["type"] = "sideways"
        d["objects"][0]["shape"] = {"cube": 1}
        collide()(d)  # names the invalid table: no second, misleading line for it

    with pytest.raises(MissionError) as info:
        mission_from_dict(edit(change))
    lines = info.value.problems
    wheres = [
        "mission.dt",
        "task 'grip'.tolerance",
        "task 'reach'.frame",
        "relations[0].type",
        "object 'table'.shape",
    ]
    for where in wheres:
        assert sum(line.startswith(where) for line in lines) == 1, (where, lines)
    assert len(lines) == len(wheres)
    assert str(info.value).endswith(f"(and {len(lines) - 1} more)")


def test_a_task_with_a_problem_is_still_a_known_name_for_relations():
    """An unknown type drops the task, but a relation naming it gets no second line."""
    lines = problems_of(edit(lambda d: task(d, "grip").update(type="joint")))
    assert len(lines) == 1 and lines[0].startswith("task 'grip'.type")


def test_a_mission_that_is_not_a_mapping_is_one_problem():
    with pytest.raises(MissionError) as info:
        mission_from_dict(["name", "robot"])
    assert info.value.problems == ["mission: must be a mapping with name, robot, tasks"]


def test_malformed_yaml_names_the_file_and_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: broken\nrobot: {model: talos}\ntasks:\n  - {name: a, type: [joints\n")
    with pytest.raises(MissionError) as info:
        load_mission(path)
    (line,) = info.value.problems
    assert line.startswith(f"{path} line ")
    assert "malformed YAML" in line
    number = int(re.search(r" line (\d+):", line).group(1))
    assert 4 <= number <= 5  # the flow sequence opened on line 4 is never closed


def test_unreadable_mission_file_is_one_problem(tmp_path):
    with pytest.raises(MissionError) as info:
        load_mission(tmp_path / "absent.yaml")
    (line,) = info.value.problems
    assert "absent.yaml: cannot read" in line


def test_a_urdf_path_is_relative_to_the_mission_file(tmp_path):
    """robot.urdf is resolved from the mission's folder, not the working directory."""
    from sotseq.robot.model import load_robot

    urdf = load_robot("ur5").urdf_path
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "arm.urdf").write_text(urdf.read_text())
    mission = {
        "name": "arm",
        "robot": {"urdf": "robots/arm.urdf"},
        "tasks": [{"name": "j", "type": "joints", "joints": ["elbow_joint"], "target": [0.5]}],
    }
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(mission))
    m = load_mission(path)
    assert m.robot.name == "arm" and m.robot.nv == 6
    assert np.allclose(m.q0, m.robot.q_reference)
