"""Smooth task transitions (issue 13): activations, both simulators, exact gradients."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from support import (
    TWO_HANDS,
    _assert_matches_central_differences,
    _every_task_point,
    _smooth_point,
    assert_same_run,
    schedule_of,
)

from sotseq.control.stack import continuous_solve, hierarchical_solve
from sotseq.control.transition import activation, activations, smoothstep
from sotseq.errors import MissionError
from sotseq.mission.model import Mission, load_mission, mission_from_dict
from sotseq.optimization import Workspace, build_problem
from sotseq.optimization.gradients import ExactGradient, state_sensitivity
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import simulate_fast
from sotseq.simulation.reference import simulate


def _two_hands(tau: float, **per_task: float) -> Mission:
    data = yaml.safe_load(open(TWO_HANDS))
    data["transition"] = tau
    for task in data["tasks"]:
        if task["name"] in per_task:
            task["transition"] = per_task[task["name"]]
    return mission_from_dict(data)


OVERLAP = {  # off the grid, overlapping
    "open_left_gripper": (0.0, 1.5037),
    "reach_left": (0.8123, 3.2071),
    "reach_right": (0.3049, 2.6012),
    "look_ahead": (0.0, 3.4551),
}


def test_smoothstep_is_a_c1_ramp_and_the_activation_gates_on_the_events():
    u = np.linspace(-0.5, 1.5, 2001)
    s, ds = smoothstep(u)
    assert s.min() == 0.0 and s.max() == 1.0 and np.all(np.diff(s) >= 0)
    np.testing.assert_allclose(np.gradient(s, u), ds, atol=2e-3)
    assert ds[0] == 0.0 and ds[-1] == 0.0 and abs(ds[np.argmin(abs(u - 0.5))] - 1.5) < 1e-6
    t = np.linspace(0.0, 2.0, 201)
    entry, removal = np.array([0.5, 0.5]), np.array([1.2, 1.2])
    idx = np.searchsorted(t, entry - 1e-10), np.searchsorted(t, removal - 1e-10)
    h, dI, dF = activation(t, idx[0], idx[1], entry, removal, np.array([0.0, 0.4]))
    # τ = 0: the hard switch, exactly 1 on [tI, tF) and 0 elsewhere
    np.testing.assert_array_equal(h[:, 0], ((t >= 0.5 - 1e-10) & (t < 1.2 - 1e-10)) * 1.0)
    assert not dI[:, 0].any() and not dF[:, 0].any()
    # τ = 0.4: 0 at tI, 1 from tI + τ to tF, ramps out to 0 at tF + τ
    at = {x: int(np.argmin(abs(t - x))) for x in (0.5, 0.7, 0.9, 1.2, 1.4, 1.6, 1.8)}
    assert h[at[0.5], 1] == 0.0 and h[at[0.9], 1] == 1.0 and h[at[1.2], 1] == 1.0
    assert h[at[0.7], 1] == pytest.approx(0.5) and h[at[1.4], 1] == pytest.approx(0.5)
    assert h[at[1.6], 1] == 0.0 and h[at[1.8], 1] == 0.0
    # the partials against differences in tI and tF
    for which, d in ((0, dI), (1, dF)):
        eps = 1e-7
        moved = [entry.copy(), removal.copy()]
        moved[which] = moved[which] + eps
        hp, _, _ = activation(t, idx[0], idx[1], moved[0], moved[1], np.array([0.0, 0.4]))
        np.testing.assert_allclose((hp - h)[:, 1] / eps, d[:, 1], atol=1e-5)


def test_continuous_solve_is_eq4_at_the_ends_and_continuous_between(rng):
    nv = 9
    J = [rng.standard_normal((m, nv)) for m in (3, 2, 4)]
    r = [rng.standard_normal(m) for m in (3, 2, 4)]
    np.testing.assert_array_equal(continuous_solve(J, r, [1, 1, 1]), hierarchical_solve(J, r))
    np.testing.assert_array_equal(
        continuous_solve(J, r, [1, 0, 1]), hierarchical_solve([J[0], J[2]], [r[0], r[2]])
    )
    # continuous in an activation, at both ends
    for h in (1e-9, 1 - 1e-9):
        near = continuous_solve(J, r, [1, h, 1])
        end = continuous_solve(J, r, [1, round(h), 1])
        assert np.abs(near - end).max() < 1e-7
    # a task above every transition is realized exactly during it
    qd = continuous_solve(J, r, [1, 0.3, 0.6])
    np.testing.assert_allclose(J[0] @ qd, r[0], atol=1e-12)
    # two in transition: the four subsets, weighted
    h1, h2 = 0.3, 0.6
    expect = (
        (1 - h1) * (1 - h2) * hierarchical_solve([J[0]], [r[0]])
        + h1 * (1 - h2) * hierarchical_solve(J[:2], r[:2])
        + (1 - h1) * h2 * hierarchical_solve([J[0], J[2]], [r[0], r[2]])
        + h1 * h2 * hierarchical_solve(J, r)
    )
    np.testing.assert_allclose(qd, expect, atol=1e-14)


def test_mission_transition_default_per_task_and_validation(tmp_path):
    mission = _two_hands(0.25, reach_left=0.0)
    taus = {t.name: t.transition for t in mission.tasks}
    assert taus["reach_left"] == 0.0 and taus["reach_right"] == 0.25
    assert all(t.transition == 0.0 for t in load_mission(TWO_HANDS).tasks)  # the default
    for bad, where in ((-0.1, "mission.transition"), (float("nan"), "mission.transition")):
        data = yaml.safe_load(open(TWO_HANDS))
        data["transition"] = bad
        with pytest.raises(MissionError, match=where):
            mission_from_dict(data)
    data = yaml.safe_load(open(TWO_HANDS))
    data["tasks"][1]["transition"] = "slow"
    with pytest.raises(MissionError, match=r"transition: must be a number"):
        mission_from_dict(data)


@pytest.mark.parametrize("tau", [0.3, 0.05])
def test_fast_matches_the_reference_with_transitions(tau):
    mission = _two_hands(tau)
    schedule = schedule_of(mission, OVERLAP, 3.7)
    ref = simulate(mission, schedule, dt=0.01)
    fast = simulate_fast(mission, schedule, dt=0.01)
    assert_same_run(ref, fast)
    # no velocity step at the switches: a ramp spreads one over τ/dt steps
    hard = simulate_fast(_two_hands(0.0), schedule, dt=0.01)
    steps = np.abs(np.diff(fast.qd[:-1], axis=0)).max()
    hard_steps = np.abs(np.diff(hard.qd[:-1], axis=0)).max()
    assert steps < (0.2 if tau > 0.1 else 0.8) * hard_steps


def test_fast_matches_the_reference_on_every_task_type_with_transitions(every_task_mission):
    mission, schedule = every_task_mission
    mission = mission.with_transition(0.25)
    assert_same_run(simulate(mission, schedule), simulate_fast(mission, schedule))


def test_a_ramp_out_outlives_the_removal_and_the_velocity_is_continuous():
    mission = _two_hands(0.4)
    schedule = schedule_of(mission, OVERLAP, 3.7)
    run = simulate_fast(mission, schedule, dt=0.01)
    k = mission.task_index("reach_right")
    tF = schedule.removal[k]
    after = (run.t > tF + 0.01) & (run.t < tF + 0.35)
    assert not run.active[after, k].any()  # removed at tF (the relations' instant)
    hard = simulate_fast(_two_hands(0.0), schedule, dt=0.01)
    assert np.abs(run.qd[after] - hard.qd[after]).max() > 1e-3  # still contributes
    # at a switch the velocity does not jump: its change over a step is O(dt)
    n = run.removal_index[k]
    assert np.abs(run.qd[n] - run.qd[n - 1]).max() < 0.05 * np.abs(run.qd[n]).max() + 1e-3


def test_the_baseline_uses_the_transitions():
    smooth = _two_hands(0.3)
    base = sequential_baseline(smooth, simulator="fast")
    run = simulate_fast(smooth, base)
    hard = simulate_fast(_two_hands(0.0), sequential_baseline(_two_hands(0.0), simulator="fast"))
    assert np.all(np.isfinite(run.regulation))
    step = np.abs(np.diff(run.qd[:-1], axis=0)).max()
    hard_step = np.abs(np.diff(hard.qd[:-1], axis=0)).max()
    assert step < 0.5 * hard_step
    np.testing.assert_allclose(
        base.removal, sequential_baseline(smooth, simulator="reference").removal, atol=1e-8
    )


@pytest.fixture(scope="module")
def smooth_two_hands():
    problem = build_problem(_two_hands(0.3))
    ws = Workspace(problem)
    x = _smooth_point(problem)
    assert ws.evaluate(x).max_violation <= 0
    return problem, x


def test_state_sensitivity_with_transitions_matches_differences(smooth_two_hands):
    problem, x = smooth_two_hands
    ws = Workspace(problem)
    run = ws.evaluate(x).result
    dt = problem.dt
    grid = np.flatnonzero(np.abs(np.round(run.t / dt) * dt - run.t) < 1e-12)
    points = np.append(grid[:: max(1, grid.size // 6)], run.t.size - 1)
    S = state_sensitivity(ws, x, points)
    h = 1e-6
    for k, name in enumerate(problem.variable_names):
        if not problem.lower[k] <= x[k] - h:
            continue
        qs = []
        for s in (1, -1):
            e = np.zeros_like(x)
            e[k] = s * h
            other = ws.evaluate(x + e).result
            idx = np.append(np.searchsorted(other.t, run.t[points[:-1]] - 1e-12), other.t.size - 1)
            qs.append(other.q[idx])
        fd = (qs[0] - qs[1]) / (2 * h)
        scale = np.abs(fd).max() + 1e-9
        assert np.abs(S[:, :, k] - fd).max() <= 1e-4 * scale + 1e-9, name


def test_exact_jacobian_with_transitions_matches_central_differences(smooth_two_hands):
    problem, x = smooth_two_hands
    ws = Workspace(problem)
    J = ExactGradient(workers=1).raw(ws, x)
    _assert_matches_central_differences(problem, x, J, (1e-5, 1e-6), floor=1e-12)


@pytest.mark.slow  # compiled kernels: the tangent of held and hinged objects
def test_exact_jacobian_with_transitions_and_objects_matches_central_differences(
    every_task_mission,
):
    """Grasps, a hinged door, releases and a gaze at a carried can, every task ramping."""
    problem, x = _every_task_point(every_task_mission)
    ws = Workspace(problem)
    problem = build_problem(problem.mission.with_transition(0.2), start=ws.evaluate(x).schedule)
    x = problem.x0
    J = ExactGradient(workers=1).raw(Workspace(problem), x)
    _assert_matches_central_differences(problem, x, J, (1e-6, 1e-5, 1e-7))


def test_the_hard_switch_is_bitwise_the_code_before_transitions():
    """transition: 0 takes the code path of before issue 13: the two-hands baseline run and
    an exact Jacobian hash to the values stored from that code (same machine, same Numba)."""
    import hashlib

    def digest(*arrays):
        h = hashlib.sha256()
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    mission = load_mission(TWO_HANDS)
    base = sequential_baseline(mission, simulator="fast")
    r = simulate_fast(mission, base)
    assert digest(r.t, r.q, r.qd, r.errors, r.regulation) == "bc6e2d4e7215c43b"
    problem = build_problem(mission, start=base)
    ws = Workspace(problem)
    rng = np.random.default_rng(0)
    x = np.clip(
        problem.x0 * (1 + 0.05 * rng.standard_normal(problem.x0.size)), problem.lower, problem.upper
    )
    assert digest(ExactGradient(1).raw(ws, x)) == "610d33c8495e1df7"
    run = ws.evaluate(x).result
    assert digest(run.q, run.qd) == "a1a631922fde1236"


@pytest.mark.parametrize("value", [-0.2, ".nan"])
def test_cli_rejects_a_bad_transition_with_one_line_and_exit_2(tmp_path, capsys, value):
    from sotseq.cli.main import EXIT_BAD_INPUT, main

    text = open(TWO_HANDS).read() + f"transition: {value}\n"
    path = tmp_path / "m.yaml"
    path.write_text(text)
    assert main(["validate", str(path)]) == EXIT_BAD_INPUT
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sotseq: error: mission.transition: must be")


def _activation_by_point(t, entry_index, removal_index, entry, removal, tau):
    """The module docstring's h, one point and task at a time in plain floats."""
    h = np.zeros((t.size, entry.size))
    for n in range(t.size):
        for k in range(entry.size):
            if n < entry_index[k]:
                rise = 0.0
            elif tau[k] > 0.0:
                u = min(max((t[n] - entry[k]) / tau[k], 0.0), 1.0)
                rise = u * u * (3.0 - 2.0 * u)
            else:
                rise = 1.0
            if n < removal_index[k]:
                fall = 1.0
            elif tau[k] > 0.0:
                u = min(max((t[n] - removal[k]) / tau[k], 0.0), 1.0)
                fall = 1.0 - u * u * (3.0 - 2.0 * u)
            else:
                fall = 0.0
            h[n, k] = rise * fall
    return h


def test_the_activations_alone_are_those_with_their_partials(rng):
    """transition.activations (what the simulators use) gives activation's h, to the bit,
    and both are the docstring's formula evaluated point by point: hard switches and
    ramps, off the grid, ramps cut short by their removal."""
    for _ in range(100):
        N, n = int(rng.integers(1, 200)), int(rng.integers(1, 6))
        t = np.sort(rng.uniform(0.0, 5.0, N))
        entry = rng.uniform(0.0, 3.0, n)
        removal = entry + rng.uniform(0.0, 3.0, n)
        tau = np.where(rng.uniform(size=n) < 0.3, 0.0, rng.uniform(0.01, 0.5, n))
        ei, ri = np.searchsorted(t, entry), np.searchsorted(t, removal)
        h, _, _ = activation(t, ei, ri, entry, removal, tau)
        alone = activations(t, ei, ri, entry, removal, tau)
        assert alone.tobytes() == h.tobytes()
        assert alone.tobytes() == _activation_by_point(t, ei, ri, entry, removal, tau).tobytes()
