"""Accelerations and torques of a run: limits, loads of held objects, exact gradients."""

from __future__ import annotations

import json

import coal
import numpy as np
import pinocchio as pin
import pytest
import yaml
from support import _assert_matches_central_differences, _carry_dict

from sotseq.cli.main import EXIT_BAD_INPUT, main
from sotseq.constraints.dynamics import RobotDynamics, accelerations, shape_inertia
from sotseq.constraints.evaluate import evaluate_constraints
from sotseq.errors import MissionError
from sotseq.mission.model import mission_from_dict
from sotseq.optimization import Workspace, build_problem
from sotseq.optimization.gradients import ExactGradient
from sotseq.outputs.run import write_run
from sotseq.simulation.reference import simulate

CAN_MASS = 0.5


def _carry_data(**constraints):
    """The carry mission of test_sensitivity (a can grasped at a regulation, a door on a
    hinge), the can weighing CAN_MASS, with some dynamics constraints."""
    data = _carry_dict()
    data["objects"][0]["mass"] = CAN_MASS
    data["constraints"].update(constraints)
    return data


# -- objects and their inertia ------------------------------------------------------------


@pytest.mark.parametrize(
    ("shape", "coal_shape"),
    [
        ({"box": [0.1, 0.2, 0.3]}, coal.Box(0.1, 0.2, 0.3)),
        ({"sphere": 0.05}, coal.Sphere(0.05)),
        ({"cylinder": [0.033, 0.12]}, coal.Cylinder(0.033, 0.12)),
        ({"capsule": [0.02, 0.1]}, coal.Capsule(0.02, 0.1)),
    ],
)
def test_default_inertia_is_the_solid_shape_as_coal_computes_it(shape, coal_shape):
    data = _carry_dict()
    data["objects"][0]["shape"] = shape
    data["objects"][0]["mass"] = 0.35
    obj = mission_from_dict(data).objects[0]
    density = 0.35 / coal_shape.computeVolume()
    expected = density * np.asarray(coal_shape.computeMomentofInertiaRelatedToCOM())
    np.testing.assert_allclose(shape_inertia(obj), expected, rtol=1e-9, atol=1e-15)


def test_an_explicit_inertia_overrides_the_shape():
    data = _carry_dict()
    data["objects"][0].update(mass=0.35, inertia=[1e-3, 2e-3, 3e-3])
    obj = mission_from_dict(data).objects[0]
    np.testing.assert_array_equal(shape_inertia(obj), np.diag([1e-3, 2e-3, 3e-3]))


# -- validation ---------------------------------------------------------------------------

BAD = [
    ("negative acceleration", {"acceleration_limits": -1.0}, "must be > 0"),
    ("NaN acceleration", {"acceleration_limits": float("nan")}, "must be a number"),
    (
        "unknown joint",
        {"acceleration_limits": {"arm_left_9_joint": 5.0}},
        "unknown joint 'arm_left_9_joint'",
    ),
    ("negative joint value", {"acceleration_limits": {"arm_left_1_joint": -5.0}}, "must be > 0"),
    ("torque fraction above 1", {"torque_limits": 1.5}, "fraction in (0, 1]"),
    ("negative torque", {"torque_limits": -0.8}, "fraction in (0, 1]"),
    ("NaN torque", {"torque_limits": {"arm_left_1_joint": float("nan")}}, "must be a number"),
]


@pytest.mark.parametrize(("label", "constraints", "message"), BAD, ids=[b[0] for b in BAD])
def test_bad_limits_are_reported_in_one_line_and_exit_2(
    tmp_path, capsys, label, constraints, message
):
    data = _carry_dict()
    data["constraints"].update(constraints)
    with pytest.raises(MissionError):
        mission_from_dict(data)
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["validate", str(path)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in err, lines


def test_a_negative_mass_is_an_error_a_mass_on_an_object_nobody_holds_is_not(tmp_path, capsys):
    data = _carry_dict()
    data["objects"][0]["mass"] = -0.1
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["validate", str(path)]) == EXIT_BAD_INPUT
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "mass" in lines[0] and "must be >= 0" in lines[0], lines
    data["objects"][0]["mass"] = 0.2
    data["objects"].append(
        {"name": "brick", "shape": {"box": [0.1, 0.1, 0.1]}, "pose": {}, "mass": 2.0}
    )
    assert mission_from_dict(data).objects[-1].mass == 2.0


# -- torques against Pinocchio ------------------------------------------------------------


@pytest.fixture(scope="module")
def carry_run(tmp_path_factory):
    """The carry mission at an overlapping schedule, simulated and written."""
    mission = mission_from_dict(_carry_data(acceleration_limits=1e4, torque_limits=1.0))
    problem = build_problem(mission)
    result = simulate(mission, problem.schedule(_carry_point(problem)))
    out = tmp_path_factory.mktemp("carry")
    write_run(out, mission, result, evaluate_constraints(mission, result))
    return mission, result, out


def test_torques_match_pinocchio_rnea_on_the_exported_trajectory(carry_run):
    """RNEA called directly on trajectory.npz: q, qd, qdd, and the can (a solid cylinder
    of CAN_MASS, as coal computes its inertia) added to the wrist body while held."""
    mission, result, out = carry_run
    npz = np.load(out / "trajectory.npz")
    t, q, qd, qdd, tau = (npz[k] for k in ("t", "q", "qd", "qdd", "tau"))
    # q̈ by the documented rule, written out as a loop: over the last point ≥ dt before
    dt = result.dt
    for n in range(t.size - 1):
        m = max((i for i in range(n + 1) if t[i] <= t[n] - dt + 1e-10), default=-1)
        before, t_before = (qd[m], t[m]) if m >= 0 else (np.zeros_like(qd[0]), t[0] - dt)
        np.testing.assert_allclose(qdd[n], (qd[n] - before) / (t[n] - t_before), atol=1e-9)
    assert np.all(qdd[-1] == 0.0)
    model = pin.Model(mission.robot.model)
    data = model.createData()
    fid = model.getFrameId("gripper_right_base_link")
    joint = model.frames[fid].parentJoint
    cyl = coal.Cylinder(0.03, 0.12)
    can = pin.Inertia(
        CAN_MASS,
        np.zeros(3),
        CAN_MASS / cyl.computeVolume() * np.asarray(cyl.computeMomentofInertiaRelatedToCOM()),
    )
    grasp = float(npz["regulation"][list(npz["task_names"]).index("close_right")])
    assert 0.0 < grasp < t[-1]
    wrist = pin.Inertia(model.inertias[joint])
    loaded = 0
    for n in range(t.size):
        held = t[n] >= grasp
        model.inertias[joint] = wrist
        if held:
            pin.forwardKinematics(model, data, q[n])
            pose = npz["object_poses"][n, 0]
            jMo = data.oMi[joint].actInv(pin.SE3(pose[:3, :3], pose[:3, 3]))
            model.inertias[joint] = wrist + can.se3Action(jMo)
            loaded += 1
        expected = pin.rnea(model, data, q[n], qd[n], qdd[n])
        np.testing.assert_allclose(tau[n], expected, rtol=1e-9, atol=1e-9)
    assert loaded > 10
    # the load is visible: without the can the held points' torques differ
    bare = RobotDynamics(mission_from_dict(_carry_dict())).torques(result)
    assert np.abs(bare - tau).max() > 0.1


def test_report_and_figure_carry_the_dynamics(carry_run):
    _, result, out = carry_run
    report = json.loads((out / "report.json").read_text())
    dyn = report["dynamics"]
    qdd = accelerations(result)
    assert dyn["max_acceleration"] == pytest.approx(np.abs(qdd).max())
    assert dyn["torque_ratio"] > 0 and dyn["payload"] == {"can": CAN_MASS}
    assert (out / "dynamics.png").stat().st_size > 10_000
    names = {c["name"] for c in report["constraints"]["values"]}
    assert {"acceleration_limits", "torque_limits", "torque_limits@lift_can"} <= names


# -- exact gradients ----------------------------------------------------------------------


def _carry_point(problem):
    x = problem.x0.copy()
    names = problem.variable_names
    for name, value in {  # overlaps, no event on a grid point, another event or t = 0
        "dtI:reach_can": 0.0247,  # not dt before another event (the q̈ window)
        "dtI:close_right": 0.6137,
        "dtF:reach_can": 2.6071,
        "dtI:reach_handle": 0.0313,
        "dtI:turn_door": 1.5213,
        "t_end": 6.0,
    }.items():
        x[names.index(name)] = value
    return x


@pytest.mark.parametrize(
    ("accel", "torque", "violated"),
    [
        (400.0, {"arm_right_2_joint": 50.0, "arm_right_4_joint": 50.0}, False),
        (30.0, 0.5, True),
    ],
    ids=["hold", "violated"],
)
def test_acceleration_and_torque_limits_match_central_differences(accel, torque, violated):
    """Largest value (the limits hold) and time-weighted violations (they do not), with
    the can's load in the right hand after its grasp (its grasp offset moves with x).

    Interior point: with the paper's hard switches, an entry at t = 0 against its bound
    has no derivative (moving it changes the velocity that the next grid point's q̈ is
    taken from: a jump of 2e-3 in the torque ratio, tried).
    """
    problem = build_problem(
        mission_from_dict(_carry_data(acceleration_limits=accel, torque_limits=torque))
    )
    ws = Workspace(problem)
    x = _carry_point(problem)
    cons = {c.name: c for c in ws.evaluate(x).constraints}
    assert (cons["torque_limits"].value > 0) == violated
    assert (cons["acceleration_limits"].value > 0) == violated
    J = ExactGradient(workers=1).raw(ws, x)
    rows = [i for i, n in enumerate(problem.constraint_names) if n.startswith(("acc", "torque"))]
    assert np.abs(J[rows]).max() > 0
    _assert_matches_central_differences(problem, x, J, (1e-6, 1e-5))


@pytest.mark.parametrize("robot_name", ["talos", "panda"])  # panda: prismatic fingers
def test_the_compiled_rnea_matches_pinocchio_at_random_states(robot_name, request, rng):
    from sotseq.robot.kinematics import build_tree
    from sotseq.robot.rnea import body_inertias, rnea_points

    robot = request.getfixturevalue(robot_name)
    model = pin.Model(robot.model)
    model.inertias[3] = model.inertias[3] + pin.Inertia.Random()  # a load on a body
    data = model.createData()
    n = 50
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    q = rng.uniform(np.maximum(lo, -3.0), np.minimum(hi, 3.0), (n, model.nq))
    v, a = rng.normal(size=(n, model.nv)), rng.normal(size=(n, model.nv))
    tau = rnea_points(
        build_tree(model), body_inertias(list(model.inertias)), model.gravity.linear, q, v, a
    )
    expected = np.array([pin.rnea(model, data, q[k], v[k], a[k]) for k in range(n)])
    assert np.abs(expected).max() > 1.0
    np.testing.assert_allclose(tau, expected, rtol=1e-10, atol=1e-10)
