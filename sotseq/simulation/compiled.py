"""The compiled simulator: Algorithm 1 in one ``@njit`` loop, held to the reference.

:func:`simulate_fast` has the inputs and outputs of :func:`sotseq.simulation.reference.simulate` and
runs the same algorithm in the same order (see that module): the same integration points
(:func:`sotseq.simulation.reference.integration_points`), regulation found by Brent's method on the
step's line (a port of SciPy's ``brentq``, same tolerances), attach/release events fired at
entry/regulation/removal in the reference's order, the tasks recomputed after a grasp, and
the exact hierarchical solve (:mod:`sotseq.control.linalg`). Kinematics come from
:mod:`sotseq.robot.kinematics`, tasks and objects from :mod:`sotseq.tasks.compiled`; the mission
is turned into arrays once by :class:`FastModel` (cached per mission by
:func:`simulate_fast`).

Shortcuts that leave the results unchanged: inactive tasks get their error only (no
Jacobian), joint tasks are a row selection in the solve, no projector after the last task,
no allocation of per-step matrices.

Early stop: the reference takes any Python callback ``stop(n, regulation)``; here the
in-kernel criteria are ``stop_on_regulation=k`` (stop after the point at which task ``k``
is found regulated, what :func:`sotseq.simulation.baseline.sequential_baseline` asks for)
and, for the optimizer's verdicts, :class:`RunChecks` (:meth:`FastModel.simulate_checked`:
stop at the first constraint known to fail). A Python ``stop`` callback is run by the
reference simulator instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from sotseq._cache import PerMission
from sotseq._jit import internal
from sotseq.control.gain import compiled_gain
from sotseq.control.linalg import level_update, project_rows
from sotseq.control.stack import RANK_THRESHOLD
from sotseq.control.transition import activations
from sotseq.errors import InvalidTarget, RegulationError, SotseqError
from sotseq.mission.model import Mission
from sotseq.schedule.model import Schedule
from sotseq.simulation.encode import (
    EVENT_ENTRY,
    EVENT_REGULATED,
    EVENT_REMOVAL,
    TASK_JOINTS,
    EncodedMission,
    Tables,
    Tree,
    encode_mission,
)
from sotseq.simulation.reference import simulate
from sotseq.simulation.result import (
    MERGE_TOLERANCE,
    REGULATION_SLACK,
    SimulationResult,
    check_latency,
    integration_points,
    transitions,
)
from sotseq.simulation.resume import Kept, RunInputs, first_difference
from sotseq.tasks.compiled import task_error
from sotseq.tasks.joint import joint_error
from sotseq.tasks.kernels import (
    STATUS_GAZE_AT_ORIGIN,
    STATUS_OK,
    fire,
    hinge_angle,
    object_pose,
    update_frame_cache,
)

__all__ = [
    "FastModel",
    "FrameCache",
    "KernelState",
    "RunChecks",
    "SolveWork",
    "TaskWork",
    "blend_solve",
    "compute_tasks",
    "error_norm",
    "fast_model",
    "kernel_state",
    "new_frame_cache",
    "new_workspaces",
    "simulate_fast",
]

#: Brent's method settings of the reference (SciPy's maxiter;
#: ``SimulationWorkspace.regulation_instant``).
_XTOL = 1e-14
_RTOL = 1e-12
_MAXITER = 100

_STATUS_BRENT_SIGN = 2
_STATUS_BRENT_MAXITER = 3
#: The run stopped at a check of :class:`RunChecks` that failed (not an error).
_STATUS_CHECK_FAILED = 4


class RunChecks(NamedTuple):
    """Constraints checked as the run reaches them: a run that fails one cannot hold.

    Each check compares a scaled constraint value g (in the same floating-point
    operations as the optimizer's g) with ``feasibility``;
    :meth:`FastModel.simulate_checked` stops at the first that fails.

    - Error check c, at the point of its event: ``(‖e_task‖ − eps)/scale + margin``, a
      termination (8b) or a regulated relation (9)–(10).
    - Velocity limits (11), at every point n but the last: c = max_j |q̇_j|/vmax_j − 1
      with the (scale, margin) of the whole run (row 0 of ``velocity_terms``) and of
      each task in the stack at n (row 1 + k); the acceleration limits likewise, on q̈
      as :func:`~sotseq.constraints.dynamics.accelerations` reads it. The reduction
      c_V is max c where c ≤ 0 throughout, else the sum of δt·c over the points where
      c > 0, so it is at least c(n) (c(n) ≤ 0), or δt(n)·c(n) (c(n) > 0, the weight of
      :func:`~sotseq.constraints.evaluate.step_weights`): where that term alone gives
      g > ``feasibility``, the constraint fails.

    Attributes:
        events: (m, 2) int: the event (0 entry, 1 removal) and the task it is of.
        tasks: (m,) int: the task whose error is checked.
        terms: (m, 3) float: eps, scale and margin of each check.
        velocity: vmax_j per joint, or empty for no velocity check.
        velocity_terms: (1 + nt, 2) float: scale, margin; NaN where not checked.
        acceleration: q̈max_j per joint, or empty for no acceleration check.
        acceleration_terms: As ``velocity_terms``.
        dt: The run's step (the window of q̈).
        feasibility: The largest g that holds.
    """

    events: np.ndarray
    tasks: np.ndarray
    terms: np.ndarray
    velocity: np.ndarray
    velocity_terms: np.ndarray
    acceleration: np.ndarray
    acceleration_terms: np.ndarray
    dt: float
    feasibility: float


class FrameCache(NamedTuple):
    """Robot frames at one configuration (see :mod:`sotseq.tasks.compiled`).

    Attributes:
        oR: Joint world rotations, (njoints, 3, 3).
        op: Joint world positions, (njoints, 3).
        place: Placement of each cached frame (rotation row-major, position), (nu, 12).
        jac: ``LOCAL_WORLD_ALIGNED`` Jacobian of each cached frame, (nu, 6, nv).
    """

    oR: np.ndarray
    op: np.ndarray
    place: np.ndarray
    jac: np.ndarray


class TaskWork(NamedTuple):
    """The tasks at one configuration: the per-run workspace of the compiled kernels.

    Attributes:
        q_probe: A configuration on a step's line, (nv,).
        E: Error of every task, (nt, mmax).
        E_probe: Error of every task at ``q_probe``, (nt, mmax).
        JJ: Jacobian of every active task, (nt, 6, nv).
        Jw: Workspace of the task Jacobians, (3, 6, nv).
        norms: ‖e‖ of every task, (nt,).
        active: Whether each task is in the stack (active, or still ramping out), (nt,).
        newly: Whether each task was found regulated in the current step, (nt,).
    """

    q_probe: np.ndarray
    E: np.ndarray
    E_probe: np.ndarray
    JJ: np.ndarray
    Jw: np.ndarray
    norms: np.ndarray
    active: np.ndarray
    newly: np.ndarray


class SolveWork(NamedTuple):
    """Workspace of the hierarchical solve (eq. 4); ``qd`` gets its q̇."""

    ids: np.ndarray
    Vb: np.ndarray
    qd: np.ndarray
    Jt: np.ndarray
    r: np.ndarray
    G: np.ndarray
    sig2: np.ndarray
    acc: np.ndarray
    mask: np.ndarray
    moving: np.ndarray


class KernelState(NamedTuple):
    """What a compiled kernel of one run works on: the encoded mission and its state.

    Attributes:
        tree: The robot's kinematic tree (:class:`~sotseq.simulation.encode.Tree`).
        used_fids: The robot frames that the tasks and objects read.
        tables: The tasks, frame slots and events (:class:`~sotseq.simulation.encode.Tables`).
        objects: The object records, changed by the grasps and releases of the run (a
            copy of the encoded ones).
        cache: The frames at the current configuration.
        probe_cache: The frames at a configuration on a step's line.
        work: The tasks at the current configuration.
    """

    tree: Tree
    used_fids: np.ndarray
    tables: Tables
    objects: np.ndarray
    cache: FrameCache
    probe_cache: FrameCache
    work: TaskWork


def new_frame_cache(enc: EncodedMission, nv: int) -> FrameCache:
    """A zeroed :class:`FrameCache` for the joints and cached frames of ``enc``.

    Args:
        enc: The encoded mission.
        nv: The number of joint velocities.
    """
    nj = enc.tree.parents.shape[0]
    nu = enc.used_fids.shape[0]
    return FrameCache(
        oR=np.zeros((nj, 3, 3)),
        op=np.zeros((nj, 3)),
        place=np.zeros((nu, 12)),
        jac=np.zeros((nu, 6, nv)),
    )


def new_workspaces(enc: EncodedMission, nv: int) -> tuple[TaskWork, SolveWork]:
    """Zeroed task and solve workspaces for the tasks of ``enc``.

    Args:
        enc: The encoded mission.
        nv: The number of joint velocities.
    """
    nt = enc.tables.tasks.shape[0]
    mmax = max([6, *enc.tables.tasks["dim"].tolist()])
    work = TaskWork(
        q_probe=np.zeros(nv),
        E=np.zeros((nt, mmax)),
        E_probe=np.zeros((nt, mmax)),
        JJ=np.zeros((nt, 6, nv)),
        Jw=np.zeros((3, 6, nv)),
        norms=np.zeros(nt),
        active=np.zeros(nt, dtype=np.bool_),
        newly=np.zeros(nt, dtype=np.bool_),
    )
    solve = SolveWork(
        ids=np.zeros(nt, dtype=np.int64),
        Vb=np.zeros((nv, nv)),
        qd=np.zeros(nv),
        Jt=np.zeros((mmax, nv)),
        r=np.zeros(mmax),
        G=np.zeros((mmax, mmax)),
        sig2=np.zeros(mmax),
        acc=np.zeros(nv),
        mask=np.zeros(nt, dtype=np.bool_),
        moving=np.zeros(nt, dtype=np.int64),
    )
    return work, solve


def kernel_state(enc: EncodedMission, work: TaskWork) -> KernelState:
    """The :class:`KernelState` of a new run of ``enc``: a copy of its objects, fresh caches.

    Args:
        enc: The encoded mission.
        work: The run's task workspace (:func:`new_workspaces`).
    """
    nv = work.q_probe.shape[0]
    return KernelState(
        enc.tree,
        enc.used_fids,
        enc.tables,
        enc.objects.copy(),
        new_frame_cache(enc, nv),
        new_frame_cache(enc, nv),
        work,
    )


class _KernelInputs(NamedTuple):
    """The schedule of one run of :func:`_simulate_kernel`, as arrays.

    Attributes:
        t: Integration points, (N,).
        entry_index: Index in ``t`` of each task's entry, (nt,).
        removal_index: Index in ``t`` of each task's removal, (nt,).
        activation: Activation h of every task at every point, (N, nt).
        q0: Initial configuration, (nv,).
        lambda_i: λI of every task (eq. 5), (nt,).
        lambda_f: λF of every task, (nt,).
        beta: β of every task, (nt,).
        rank_threshold: Rank threshold of the hierarchical solve.
        stop_task: Stop after the point at which this task is found regulated (−1: none).
        velocity_limits: One bound per joint on q̇, or empty for none.
        latency: Controller latency T [s] (0: none): the q̇ applied on [t_n, t_{n+1}] is
            the mean of the command signal over [t_n − T, t_{n+1} − T] (:func:`_delay`).
        commands: The controller's command at every point, (N, nv) ((1, nv) if T = 0).
        cursor: The point whose hold interval holds t_n − T, (1,) (advances with n).
        start: The first point simulated: the log holds the points before it, from an
            earlier run that they are the same in (:mod:`sotseq.simulation.resume`).
        check_points: The point of each error check of :class:`RunChecks`.
        check_tasks: The task whose error each check bounds.
        check_terms: eps, scale and margin of each check, (m, 3).
        check_velocity: vmax per joint of the velocity check (empty: none).
        check_velocity_terms: Its scale and margin, whole run then per task, (1 + nt, 2).
        check_acceleration: q̈max per joint of the acceleration check (empty: none).
        check_acceleration_terms: As ``check_velocity_terms``.
        check_dt: The step of the run.
        feasibility: The largest scaled value that holds.
    """

    t: np.ndarray
    entry_index: np.ndarray
    removal_index: np.ndarray
    activation: np.ndarray
    q0: np.ndarray
    lambda_i: np.ndarray
    lambda_f: np.ndarray
    beta: np.ndarray
    rank_threshold: float
    stop_task: int
    velocity_limits: np.ndarray
    latency: float
    commands: np.ndarray
    cursor: np.ndarray
    start: int
    check_points: np.ndarray
    check_tasks: np.ndarray
    check_terms: np.ndarray
    check_velocity: np.ndarray
    check_velocity_terms: np.ndarray
    check_acceleration: np.ndarray
    check_acceleration_terms: np.ndarray
    check_dt: float
    feasibility: float


class _KernelLog(NamedTuple):
    """What :func:`_simulate_kernel` records at each point (see ``SimulationResult``).

    Besides the result's fields: ``found``, the point at which each regulation instant
    was found (−1: none); ``history``, the objects after each point at which a grasp or
    release changed them, at ``history_points``, ``history_count[0]`` of them. With
    them a later run can start from any point of this one (:mod:`sotseq.simulation.resume`).
    """

    q: np.ndarray
    qd: np.ndarray
    errors: np.ndarray
    active: np.ndarray
    object_poses: np.ndarray
    hinge_angles: np.ndarray
    grasp_gap: np.ndarray
    regulation: np.ndarray
    found: np.ndarray
    history: np.ndarray
    history_points: np.ndarray
    history_count: np.ndarray


# ---------------------------------------------------------------------------------------
# Kernel
# ---------------------------------------------------------------------------------------


@internal
def _has_event(events, task, event):  # type: ignore[no-untyped-def]
    """Whether ``task``'s ``event`` grasps or releases an object."""
    for i in range(events.shape[0]):
        if events[i].task == task and events[i].event == event:
            return True
    return False


@internal
def error_norm(e, m):  # type: ignore[no-untyped-def]
    """‖e[:m]‖."""
    s = 0.0
    for a in range(m):
        s += e[a] * e[a]
    return math.sqrt(s)


@internal
def compute_tasks(tables, objs, cache, work, q):  # type: ignore[no-untyped-def]
    """Errors of every task (Jacobians of the active ones) and their norms at ``q``.

    ``cache`` holds the frames at ``q``; the results go to ``work`` (a :class:`TaskWork`).

    Returns:
        (status, task): ``STATUS_OK`` or the first error and its task.
    """
    tasks = tables.tasks
    frames = tables.frames
    place = cache.place
    jac = cache.jac
    E = work.E
    JJ = work.JJ
    Jw = work.Jw
    for k in range(tasks.shape[0]):
        if tasks[k].type == TASK_JOINTS:
            joint_error(tasks, tables.jidx, tables.jtarget, q, k, E[k])
        else:
            st = task_error(tasks, frames, objs, place, jac, k, work.active[k], E, JJ, Jw)
            if st != STATUS_OK:
                return st, k
        work.norms[k] = error_norm(E[k], tasks[k].dim)
    return STATUS_OK, -1


@internal
def _probe_norm(tree, used_fids, tables, objs, probe, jac, work, k, q0, qd, s):  # type: ignore[no-untyped-def]
    """‖e_k‖ at ``q0 + s q̇`` (``SimulationWorkspace.error_norm_on_line``); NaN on a task error.

    ``probe`` is the frame cache of the probe (its Jacobians are not computed: ``jac``).
    """
    qp = work.q_probe
    for i in range(q0.shape[0]):
        qp[i] = q0[i] + s * qd[i]
    no = np.bool_(False)  # (np.bool_: no literal-specialized copy of the callees)
    update_frame_cache(tree, used_fids, qp, probe.oR, probe.op, probe.place, jac, no)
    tasks = tables.tasks
    if tasks[k].type == TASK_JOINTS:
        joint_error(tasks, tables.jidx, tables.jtarget, qp, k, work.E_probe[k])
    else:
        st = task_error(
            tasks, tables.frames, objs, probe.place, jac, k, no, work.E_probe, work.JJ, work.Jw
        )
        if st != STATUS_OK:
            return math.nan
    return error_norm(work.E_probe[k], tasks[k].dim)


@internal
def _brentq(tree, used_fids, tables, objs, probe, jac, work, k, q0, qd, h, eps):  # type: ignore[no-untyped-def]
    """Root of ‖e_k(q0 + s q̇)‖ − ε on [0, h]: SciPy's ``brentq`` (C version), ported.

    Returns:
        (s, status).
    """
    xpre = 0.0
    xcur = h
    xblk = 0.0
    fblk = 0.0
    spre = 0.0
    scur = 0.0
    fpre = _probe_norm(tree, used_fids, tables, objs, probe, jac, work, k, q0, qd, xpre) - eps
    fcur = _probe_norm(tree, used_fids, tables, objs, probe, jac, work, k, q0, qd, xcur) - eps
    if math.isnan(fpre) or math.isnan(fcur):
        return 0.0, STATUS_GAZE_AT_ORIGIN
    if fpre == 0.0:
        return xpre, STATUS_OK
    if fcur == 0.0:
        return xcur, STATUS_OK
    if (fpre < 0.0) == (fcur < 0.0):
        return 0.0, _STATUS_BRENT_SIGN
    for _ in range(_MAXITER):
        if fpre != 0.0 and fcur != 0.0 and ((fpre < 0.0) != (fcur < 0.0)):
            xblk = xpre
            fblk = fpre
            spre = xcur - xpre
            scur = spre
        if abs(fblk) < abs(fcur):
            xpre = xcur
            xcur = xblk
            xblk = xpre
            fpre = fcur
            fcur = fblk
            fblk = fpre
        delta = (_XTOL + _RTOL * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur, STATUS_OK
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)  # interpolate
            else:
                dpre = (fpre - fcur) / (xpre - xcur)  # extrapolate
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre = scur  # good short step
                scur = stry
            else:
                spre = sbis  # bisect
                scur = sbis
        else:
            spre = sbis  # bisect
            scur = sbis
        xpre = xcur
        fpre = fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0.0 else -delta
        fcur = _probe_norm(tree, used_fids, tables, objs, probe, jac, work, k, q0, qd, xcur) - eps
        if math.isnan(fcur):
            return 0.0, STATUS_GAZE_AT_ORIGIN
    return xcur, _STATUS_BRENT_MAXITER


@internal
def _solve(tasks, jidx, active, norms, E, JJ, solve, li, lf, beta, threshold):  # type: ignore[no-untyped-def]
    """Joint velocity of the active tasks into ``solve.qd`` (hierarchical solve, eq. 4)."""
    qd = solve.qd
    nv = qd.shape[0]
    for c in range(nv):
        qd[c] = 0.0
    ids = solve.ids
    n_ids = 0
    for k in range(tasks.shape[0]):
        if active[k]:
            ids[n_ids] = k
            n_ids += 1
    Vb = solve.Vb
    nb = 0
    Jt = solve.Jt
    r = solve.r
    for i in range(n_ids):
        k = ids[i]
        tk = tasks[k]
        m = tk.dim
        # gain, eq. (5) (:func:`sotseq.control.gain.gain_value`), ė* = −λ(‖e‖) e
        lam = compiled_gain(li[k], lf[k], beta[k], norms[k])
        if tk.type == TASK_JOINTS:  # J is a row selection
            for a in range(m):
                col = jidx[tk.jptr + a]
                for c in range(nv):
                    Jt[a, c] = 0.0
                Jt[a, col] = 1.0
                r[a] = -lam * E[k, a] - qd[col]
        else:
            J = JJ[k]
            for a in range(m):
                acc = 0.0
                for c in range(nv):
                    acc += J[a, c] * qd[c]
                    Jt[a, c] = J[a, c]
                r[a] = -lam * E[k, a] - acc
        project_rows(Jt, m, Vb, nb)  # J P (nothing to remove for the first task)
        nb = level_update(Jt, m, r, qd, Vb, nb, i < n_ids - 1, threshold, solve.G, solve.sig2)


@internal
def blend_solve(tasks, jidx, h, active, norms, E, JJ, solve, li, lf, beta, threshold):  # type: ignore[no-untyped-def]
    """q̇ of the tasks with activation ``h`` > 0 (``active``) into ``solve.qd``.

    The continuous inverse at task level (``sotseq.control.stack.continuous_solve``, the same
    subsets in the same order). Without a task in transition, :func:`_solve` itself.
    """
    n_mv = 0
    for k in range(tasks.shape[0]):
        if active[k] and h[k] < 1.0:
            solve.moving[n_mv] = k
            n_mv += 1
    if n_mv == 0:
        _solve(tasks, jidx, active, norms, E, JJ, solve, li, lf, beta, threshold)
        return
    nv = solve.qd.shape[0]
    acc = solve.acc
    mask = solve.mask
    for c in range(nv):
        acc[c] = 0.0
    for sub in range(1 << n_mv):
        w = 1.0
        for k in range(tasks.shape[0]):
            mask[k] = active[k]
        for b in range(n_mv):
            k = solve.moving[b]
            if (sub >> b) & 1:
                w *= h[k]
            else:
                w *= 1.0 - h[k]
                mask[k] = False
        if w == 0.0:
            continue
        _solve(tasks, jidx, mask, norms, E, JJ, solve, li, lf, beta, threshold)
        for c in range(nv):
            acc[c] += w * solve.qd[c]
    for c in range(nv):
        solve.qd[c] = acc[c]


@internal
def _snapshot(hinged, objs, place, n, pose_log, hinge_log, gap_log):  # type: ignore[no-untyped-def]
    """Poses, hinge angles and grasp gaps at point ``n`` (``SimulationWorkspace.snapshot``)."""
    for o in range(objs.shape[0]):
        R, p = object_pose(objs, place, o)
        for a in range(3):
            for b in range(3):
                pose_log[n, o, a, b] = R[3 * a + b]
            pose_log[n, o, a, 3] = p[a]
            pose_log[n, o, 3, a] = 0.0
        pose_log[n, o, 3, 3] = 1.0
    for i in range(hinged.shape[0]):
        o = hinged[i]
        theta, rho, z, _ = hinge_angle(objs, place, o)
        hinge_log[n, i] = theta
        ob = objs[o]
        gap_log[n, i] = math.hypot(rho - ob.g_rho0, z - ob.g_z0) if ob.held else 0.0


@internal
def _saturate(qd, vmax):  # type: ignore[no-untyped-def]
    """Scale q̇ uniformly so that every |q̇_i| ≤ vmax_i (its direction is kept)."""
    s = 1.0
    for i in range(qd.shape[0]):
        r = abs(qd[i]) / vmax[i]
        if r > s:
            s = r
    if s > 1.0:
        for i in range(qd.shape[0]):
            qd[i] = qd[i] / s


@internal
def _delay(qd, commands, t, n, delay, cursor):  # type: ignore[no-untyped-def]
    """Controller latency: log the command ``qd`` of point n, replace it by the q̇ applied.

    The applied q̇ on [t_n, t_{n+1}] is the mean of the command signal u over
    [t_n − T, t_{n+1} − T]: u is ``commands[k]`` on [t_k, t_{k+1}] and zero before
    t = 0; overlaps shorter than ``MERGE_TOLERANCE`` are ignored, and a window within
    one hold interval gives that command itself (bitwise). ``cursor[0]`` is the point
    whose interval holds t_n − T.
    """
    nv = qd.shape[0]
    for i in range(nv):
        commands[n, i] = qd[i]
        qd[i] = 0.0
    if n + 1 >= t.shape[0]:
        return  # the last point: nothing is applied after it
    a = t[n] - delay
    b = t[n + 1] - delay
    m = cursor[0]
    while m < n and t[m + 1] <= a + MERGE_TOLERANCE:
        m += 1
    cursor[0] = m
    total = min(b, t[0]) - a  # the part before the start: u = 0
    if total <= MERGE_TOLERANCE:
        total = 0.0
    parts = 1 if total > 0.0 else 0
    only = -1
    k = m
    while k <= n and t[k] < b - MERGE_TOLERANCE:
        w = min(b, t[k + 1]) - max(a, t[k])
        if w > MERGE_TOLERANCE:
            for i in range(nv):
                qd[i] += w * commands[k, i]
            total += w
            parts += 1
            only = k
        k += 1
    if parts == 1 and only >= 0:  # one command covers the window: itself
        for i in range(nv):
            qd[i] = commands[only, i]
    elif parts > 1:
        for i in range(nv):
            qd[i] = qd[i] / total


@internal
def _regulations_in_step(state, inputs, log, n):  # type: ignore[no-untyped-def]
    """Regulation inside the step before point n, found on its line; the grasps it fires.

    The grasps fire once every instant of the step is found, each at q(tR) on the step's
    line.

    Returns:
        (whether an object was grasped or released, status, task of the error).
    """
    tables = state.tables
    work = state.work
    probe = state.probe_cache
    jac = state.cache.jac
    t = inputs.t
    regulation = log.regulation
    nt = tables.tasks.shape[0]
    nv = inputs.q0.shape[0]
    on_regulated = np.int64(EVENT_REGULATED)  # np.int64: no literal-specialized fire()
    changed = False
    for k in range(nt):
        tol = tables.tasks[k].tol
        if (
            log.active[n - 1, k]
            and math.isnan(regulation[k])
            and work.norms[k] <= tol + REGULATION_SLACK
        ):
            h = t[n] - t[n - 1]
            if work.norms[k] >= tol:  # within REGULATION_SLACK of ε at the end
                regulation[k] = t[n - 1] + h
            else:
                s, st = _brentq(
                    state.tree,
                    state.used_fids,
                    tables,
                    state.objects,
                    probe,
                    jac,
                    work,
                    k,
                    log.q[n - 1],
                    log.qd[n - 1],
                    h,
                    tol,
                )
                if st != STATUS_OK:
                    return changed, st, k
                regulation[k] = t[n - 1] + s
            log.found[k] = n
            work.newly[k] = True
    for k in range(nt):  # grasps fire once every instant of this step is found,
        if work.newly[k]:  # at q(tR) on the step's line
            work.newly[k] = False
            if _has_event(tables.events, k, on_regulated):
                s = regulation[k] - t[n - 1]
                qp = work.q_probe
                for i in range(nv):
                    qp[i] = log.q[n - 1, i] + s * log.qd[n - 1, i]
                no = np.bool_(False)
                update_frame_cache(
                    state.tree, state.used_fids, qp, probe.oR, probe.op, probe.place, jac, no
                )
                changed |= fire(tables.events, state.objects, probe.place, k, on_regulated)
    return changed, STATUS_OK, -1


@internal
def _fire_point_events(state, inputs, log, n):  # type: ignore[no-untyped-def]
    """The entries (with a regulation at entry) and removals of point n, in that order.

    Returns:
        Whether an object was grasped or released.
    """
    tables = state.tables
    objs = state.objects
    place = state.cache.place
    # events as np.int64: no literal-specialized copies of fire()
    on_entry = np.int64(EVENT_ENTRY)
    on_regulated = np.int64(EVENT_REGULATED)
    on_removal = np.int64(EVENT_REMOVAL)
    regulation = log.regulation
    changed = False
    for k in range(tables.tasks.shape[0]):
        if inputs.entry_index[k] == n:
            changed |= fire(tables.events, objs, place, k, on_entry)
            if state.work.norms[k] <= tables.tasks[k].tol + REGULATION_SLACK and math.isnan(
                regulation[k]
            ):
                regulation[k] = inputs.t[n]
                log.found[k] = n
                changed |= fire(tables.events, objs, place, k, on_regulated)
    for k in range(tables.tasks.shape[0]):
        if inputs.removal_index[k] == n:
            changed |= fire(tables.events, objs, place, k, on_removal)
    return changed


@internal
def _record_point(state, qd, inputs, log, n, q):  # type: ignore[no-untyped-def]
    """q, q̇, the error norms, the active set and the objects at point n, into ``log``."""
    for i in range(q.shape[0]):
        log.q[n, i] = q[i]
        log.qd[n, i] = qd[i]
    for k in range(state.tables.tasks.shape[0]):
        log.errors[n, k] = state.work.norms[k]
        log.active[n, k] = inputs.entry_index[k] <= n and n < inputs.removal_index[k]
    _snapshot(
        state.tables.hinged,
        state.objects,
        state.cache.place,
        n,
        log.object_poses,
        log.hinge_angles,
        log.grasp_gap,
    )


@internal
def _keep_objects(objs, log, n):  # type: ignore[no-untyped-def]
    """The objects after point n, into the log's history (a grasp or release changed them)."""
    j = log.history_count[0]
    for o in range(objs.shape[0]):
        log.history[j, o] = objs[o]
    log.history_points[j] = n
    log.history_count[0] = j + 1


@internal
def _check_fails(inputs, log, n):  # type: ignore[no-untyped-def]
    """Whether a check of :class:`RunChecks` at point n fails."""
    for c in range(inputs.check_points.shape[0]):
        if inputs.check_points[c] == n:
            terms = inputs.check_terms[c]
            g = (log.errors[n, inputs.check_tasks[c]] - terms[0]) / terms[1] + terms[2]
            if g > inputs.feasibility:
                return True
    t = inputs.t
    if n == t.shape[0] - 1:  # q̇ and q̈ are 0 at the last point
        return False
    vmax = inputs.check_velocity
    if vmax.shape[0] > 0:
        c = -math.inf
        for i in range(vmax.shape[0]):
            c = max(c, abs(log.qd[n, i]) / vmax[i])
        if _limit_fails(c - 1.0, n, inputs.check_velocity_terms, inputs, log):
            return True
    amax = inputs.check_acceleration
    if amax.shape[0] > 0:  # q̈ as constraints.dynamics.accelerations reads it
        dt = inputs.check_dt
        start = t[n] - dt + MERGE_TOLERANCE
        m = n
        while m >= 0 and t[m] > start:
            m -= 1
        delta = t[n] - (t[m] if m >= 0 else t[0] - dt)
        c = -math.inf
        for i in range(amax.shape[0]):
            before = log.qd[m, i] if m >= 0 else 0.0
            c = max(c, abs((log.qd[n, i] - before) / delta) / amax[i])
        if _limit_fails(c - 1.0, n, inputs.check_acceleration_terms, inputs, log):
            return True
    return False


@internal
def _limit_fails(c, n, terms, inputs, log):  # type: ignore[no-untyped-def]
    """Whether c(n) of a limit signal breaks its whole-run row or an active task's row.

    c(n) ≤ 0 bounds c_V from below; c(n) > 0 through its term δt(n)·c(n) of the sum.
    """
    if c > 0.0:
        t = inputs.t
        after = t[n + 1] - t[n]
        before = t[n] - t[n - 1] if n > 0 else 0.0
        c = 0.5 * (after + before) * c
    for row in range(terms.shape[0]):
        if row > 0 and not log.active[n, row - 1]:
            continue
        if (
            terms[row, 0] == terms[row, 0]
            and c / terms[row, 0] + terms[row, 1] > inputs.feasibility
        ):
            return True
    return False


@njit(cache=True)
def _simulate_kernel(state, solve, inputs, log):  # type: ignore[no-untyped-def]
    """Algorithm 1, statement for statement like ``sotseq.simulation.reference.simulate``.

    Runs ``inputs`` (a :class:`_KernelInputs`) on ``state`` (a :class:`KernelState`) with
    the solve workspace ``solve``, into ``log`` (a :class:`_KernelLog`).
    ``inputs.velocity_limits`` (one bound per joint, or empty for none) saturates the
    controller's q̇ by uniform scaling (:func:`_saturate`) after each solve;
    ``inputs.latency`` T > 0 then applies on each step the command of T earlier
    (:func:`_delay`), which is what is recorded and integrated.

    The run stops at the first point where a check of :class:`RunChecks` fails (an
    error check of ``inputs.check_points``, or a velocity or acceleration limit; status
    ``_STATUS_CHECK_FAILED``).

    A run resumed at ``inputs.start`` > 0 finds the points before it in ``log`` and the
    objects as they were there in ``state``; it checks those points, then goes on with
    the step from the last of them, as the whole run would.

    Returns:
        (number of points run, status, task of the error).
    """
    t = inputs.t
    N = t.shape[0]
    tables = state.tables
    cache = state.cache
    work = state.work
    nt = tables.tasks.shape[0]
    nv = inputs.q0.shape[0]
    q = inputs.q0.copy()
    start = inputs.start
    for n in range(start):
        if _check_fails(inputs, log, n):
            return n + 1, _STATUS_CHECK_FAILED, -1
    if start > 0:
        h = t[start] - t[start - 1]
        for i in range(nv):
            q[i] = log.q[start - 1, i] + h * log.qd[start - 1, i]
    last = N
    for n in range(start, N):
        update_frame_cache(
            state.tree,
            state.used_fids,
            q,
            cache.oR,
            cache.op,
            cache.place,
            cache.jac,
            np.bool_(True),
        )
        for k in range(nt):  # in the stack: active, or still ramping out
            work.active[k] = inputs.activation[n, k] > 0.0
        st, bad = compute_tasks(tables, state.objects, cache, work, q)
        if st != STATUS_OK:
            return n, st, bad
        changed = False
        if n > 0:  # regulation inside the previous step, found on its line
            changed, st, bad = _regulations_in_step(state, inputs, log, n)
            if st != STATUS_OK:
                return n, st, bad
        changed |= _fire_point_events(state, inputs, log, n)
        if changed:  # a grasp changes what the tasks see
            st, bad = compute_tasks(tables, state.objects, cache, work, q)
            if st != STATUS_OK:
                return n, st, bad
            _keep_objects(state.objects, log, n)
        blend_solve(
            tables.tasks,
            tables.jidx,
            inputs.activation[n],
            work.active,
            work.norms,
            work.E,
            work.JJ,
            solve,
            inputs.lambda_i,
            inputs.lambda_f,
            inputs.beta,
            inputs.rank_threshold,
        )
        if inputs.velocity_limits.shape[0] > 0:
            _saturate(solve.qd, inputs.velocity_limits)
        if inputs.latency > 0.0:  # q̇ applied now: the command of T ago
            _delay(solve.qd, inputs.commands, t, n, inputs.latency, inputs.cursor)
        _record_point(state, solve.qd, inputs, log, n, q)
        if _check_fails(inputs, log, n):
            return n + 1, _STATUS_CHECK_FAILED, -1
        if inputs.stop_task >= 0 and not math.isnan(log.regulation[inputs.stop_task]):
            last = n + 1
            break
        if n < N - 1:
            h = t[n + 1] - t[n]
            for i in range(nv):
                q[i] = q[i] + h * solve.qd[i]
    for k in range(nt):
        log.active[last - 1, k] = False
    for i in range(nv):
        log.qd[last - 1, i] = 0.0
    return last, STATUS_OK, -1


# ---------------------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------------------


class FastModel:
    """A mission encoded once for the compiled simulator.

    Args:
        mission: The mission (never modified).

    Raises:
        SotseqError: A joint, frame or task type the compiled path does not support.
    """

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.encoded = encode_mission(mission)
        self.n_tasks = len(mission.tasks)
        self.nv = mission.robot.nv
        self.n_objects = int(self.encoded.objects.shape[0])
        self.n_hinged = int(self.encoded.tables.hinged.shape[0])
        #: Whole runs kept to resume later runs from (:mod:`sotseq.simulation.resume`).
        self.bases: Kept[RunInputs, _KernelLog] = Kept(first_difference)

    def simulate(
        self,
        schedule: Schedule,
        dt: float | None = None,
        *,
        stop_on_regulation: int | None = None,
        velocity_limits: np.ndarray | None = None,
        latency: float = 0.0,
    ) -> SimulationResult:
        """Run a schedule, like :func:`sotseq.simulation.reference.simulate`.

        Args:
            schedule: Entry/removal times and gains of every task.
            dt: Euler step [s] (default: the mission's).
            stop_on_regulation: Stop after the point at which this task (index) is found
                regulated, as the reference does with ``stop=lambda n, reg: isfinite(reg[k])``.
            velocity_limits: Joint velocity bounds (one per joint, > 0) that the
                controller keeps by scaling q̇ uniformly when a joint would exceed its
                bound (the direction of q̇ kept; see :mod:`sotseq.execution.execute`). Default: no
                saturation, the run of the reference simulator.
            latency: Controller latency T [s]: the joints receive the (saturated)
                command of T earlier, zero before it has arrived; on each step the mean
                of that delayed signal (:func:`~sotseq.simulation.result.check_latency`).
                0 (default): no delay, the code path of before.

        Raises:
            SotseqError: A non-positive ``dt`` or gain, a negative or non-finite
                ``latency``, or a schedule of the wrong size.
            ValueError: A gaze target at its frame's origin, or a regulation root that
                Brent's method cannot bracket (as the reference).
            RuntimeError: Brent's method did not converge (as SciPy).
        """
        result = self._run(schedule, dt, stop_on_regulation, velocity_limits, latency, None)
        assert result is not None
        return result

    def simulate_checked(self, schedule: Schedule, checks: RunChecks) -> SimulationResult | None:
        """:meth:`simulate` at ``checks.dt``, or None as soon as one of ``checks`` fails.

        For a verdict: a run that breaks a termination (8b) or a regulated relation
        (9)–(10) at an event, or a velocity or acceleration limit, stops there (near the
        fridge's result most of the search's trials fail, half of those at an event
        about half-way through the run).
        """
        return self._run(schedule, checks.dt, None, None, 0.0, checks)

    def run_inputs(self, schedule: Schedule, dt: float | None = None) -> RunInputs:
        """What a run of ``schedule`` at ``dt`` (default: the mission's) depends on.

        Raises:
            SotseqError: A non-positive ``dt`` or gain, or a schedule of the wrong size.
        """
        dt = float(dt if dt is not None else self.mission.dt)
        if dt <= 0:
            raise SotseqError(f"dt must be > 0, got {dt}")
        n = self.n_tasks
        for name in ("entry", "removal", "lambda_i", "lambda_f", "beta"):
            if np.shape(getattr(schedule, name)) != (n,):
                raise SotseqError(f"schedule.{name} must have one value per task ({n})")
        gains = np.array([schedule.lambda_i, schedule.lambda_f, schedule.beta], dtype=np.float64)
        if np.any(gains <= 0):  # as the reference
            raise SotseqError("gains must be > 0 (eq. 5)")
        t, entry, removal = integration_points(schedule, dt)
        h = activations(
            t, entry, removal, schedule.entry, schedule.removal, transitions(self.mission)
        )
        return RunInputs(
            np.ascontiguousarray(t, dtype=np.float64),
            np.ascontiguousarray(entry, dtype=np.int64),
            np.ascontiguousarray(removal, dtype=np.int64),
            np.ascontiguousarray(h, dtype=np.float64),
            gains,
        )

    def _run(
        self,
        schedule: Schedule,
        dt: float | None,
        stop_on_regulation: int | None,
        velocity_limits: np.ndarray | None,
        latency: float,
        checks: RunChecks | None,
    ) -> SimulationResult | None:
        mission = self.mission
        run = self.run_inputs(schedule, dt)
        dt = float(dt if dt is not None else mission.dt)
        n = self.n_tasks
        stop_task = -1
        if stop_on_regulation is not None:
            stop_task = int(stop_on_regulation)
            if not 0 <= stop_task < n:
                raise SotseqError(f"stop_on_regulation must be a task index in [0, {n})")
        vmax = np.zeros(0)
        if velocity_limits is not None:
            vmax = np.array(velocity_limits, dtype=np.float64).reshape(-1)
            if vmax.shape != (self.nv,) or not np.all(vmax > 0):
                raise SotseqError(f"velocity_limits must be {self.nv} positive values")
        delay = check_latency(latency)
        t, entry_idx, removal_idx, h_log = run.t, run.entry_index, run.removal_index, run.activation
        li, lf, beta = run.gains
        N = t.size
        resumable = stop_task < 0 and vmax.size == 0 and delay == 0.0
        base, start = self.bases.best(run) if resumable else (None, 0)
        log = self._new_log(N, base, start)
        enc = self.encoded
        work, solve = new_workspaces(enc, self.nv)
        state = kernel_state(enc, work)
        kept = log.history_count[0]
        if kept > 0:  # the objects as they were before the start
            state.objects[:] = log.history[kept - 1]
        inputs = _KernelInputs(
            t,
            entry_idx,
            removal_idx,
            h_log,
            np.array(mission.q0, dtype=np.float64),
            li,
            lf,
            beta,
            float(RANK_THRESHOLD),
            stop_task,
            vmax,
            delay,
            np.zeros((N if delay > 0.0 else 1, self.nv)),
            np.zeros(1, dtype=np.int64),
            start,
            *_check_arrays(checks, entry_idx, removal_idx),
        )
        last, status, bad = _simulate_kernel(state, solve, inputs, log)
        if status == _STATUS_CHECK_FAILED:
            return None
        if status != STATUS_OK:
            self._raise(status, int(bad), float(t[min(int(last), N - 1)]))
        if resumable:  # copies: the result's arrays are the caller's
            kept = _KernelLog(*(np.copy(a) for a in log))
            key = RunInputs(t.copy(), entry_idx.copy(), removal_idx.copy(), h_log, run.gains)
            self.bases.add(key, kept, sum(a.nbytes for a in (*kept, h_log)))
        return SimulationResult(
            t=t,
            q=log.q,
            qd=log.qd,
            errors=log.errors,
            active=log.active,
            regulation=log.regulation,
            entry_index=entry_idx,
            removal_index=removal_idx,
            object_poses=log.object_poses,
            hinge_angles=log.hinge_angles,
            grasp_gap=log.grasp_gap,
            schedule=schedule,
            dt=dt,
        ).select(slice(0, int(last)))

    def _new_log(self, N: int, base: tuple[RunInputs, _KernelLog] | None, start: int) -> _KernelLog:
        """The log of a run of N points; with a base, its first ``start`` points from it.

        The regulation instants found before the start and the objects' history up to
        it come with them.
        """
        n = self.n_tasks
        log = _KernelLog(
            q=np.zeros((N, self.mission.robot.nq)),
            qd=np.zeros((N, self.nv)),
            errors=np.zeros((N, n)),
            active=np.zeros((N, n), dtype=bool),
            object_poses=np.zeros((N, self.n_objects, 4, 4)),
            hinge_angles=np.zeros((N, self.n_hinged)),
            grasp_gap=np.zeros((N, self.n_hinged)),
            regulation=np.full(n, np.nan),
            found=np.full(n, -1, dtype=np.int64),
            history=np.zeros(
                (max(1, self.encoded.tables.events.shape[0]), self.n_objects),
                dtype=self.encoded.objects.dtype,
            ),
            history_points=np.zeros(max(1, self.encoded.tables.events.shape[0]), dtype=np.int64),
            history_count=np.zeros(1, dtype=np.int64),
        )
        if base is None:
            return log
        old = base[1]
        for name in ("q", "qd", "errors", "active", "object_poses", "hinge_angles", "grasp_gap"):
            getattr(log, name)[:start] = getattr(old, name)[:start]
        before = (old.found >= 0) & (old.found < start)
        log.regulation[before] = old.regulation[before]
        log.found[before] = old.found[before]
        kept = int(np.searchsorted(old.history_points[: old.history_count[0]], start))
        log.history[:kept] = old.history[:kept]
        log.history_points[:kept] = old.history_points[:kept]
        log.history_count[0] = kept
        return log

    def _raise(self, status: int, task: int, when: float) -> None:
        name = self.mission.tasks[task].name if 0 <= task < self.n_tasks else "?"
        if status == STATUS_GAZE_AT_ORIGIN:
            raise InvalidTarget(f"task '{name}': the target is at the frame's origin (t = {when})")
        if status == _STATUS_BRENT_SIGN:
            raise RegulationError(
                f"task '{name}': f(a) and f(b) must have different signs (regulation root "
                f"finding in the step ending at t = {when})"
            )
        if status == _STATUS_BRENT_MAXITER:
            raise RegulationError(f"task '{name}': regulation root finding failed to converge")
        raise SotseqError(f"compiled simulator failed with status {status}")  # pragma: no cover


def _check_arrays(
    checks: RunChecks | None, entry_index: np.ndarray, removal_index: np.ndarray
) -> tuple[Any, ...]:
    """The kernel's check inputs (see :class:`_KernelInputs`)."""
    if checks is None:
        none, rows = np.zeros(0, dtype=np.int64), np.zeros((0, 2))
        return none, none, np.zeros((0, 3)), np.zeros(0), rows, np.zeros(0), rows, 0.0, 0.0
    events = np.asarray(checks.events, dtype=np.int64).reshape(-1, 2)
    points = np.where(events[:, 0] == 0, entry_index[events[:, 1]], removal_index[events[:, 1]])
    # fresh writable C arrays: the kernel's input types are those of a run without checks
    return (
        np.array(points, dtype=np.int64),
        np.array(checks.tasks, dtype=np.int64),
        np.array(checks.terms, dtype=np.float64).reshape(-1, 3),
        np.array(checks.velocity, dtype=np.float64),
        np.array(checks.velocity_terms, dtype=np.float64).reshape(-1, 2),
        np.array(checks.acceleration, dtype=np.float64),
        np.array(checks.acceleration_terms, dtype=np.float64).reshape(-1, 2),
        float(checks.dt),
        float(checks.feasibility),
    )


#: The :class:`FastModel` of a mission, encoded on first use and cached.
fast_model: PerMission[Mission, FastModel] = PerMission(FastModel)


def simulate_fast(
    mission: Mission,
    schedule: Schedule,
    dt: float | None = None,
    stop: Callable[[int, np.ndarray], bool] | None = None,
    *,
    stop_on_regulation: int | None = None,
) -> SimulationResult:
    """Compiled :func:`sotseq.simulation.reference.simulate`: same inputs, same outputs.

    Args:
        mission: The mission (encoded once, then cached).
        schedule: Entry/removal times and gains of every task.
        dt: Euler step [s] (default: the mission's).
        stop: A Python early-stop callback ``stop(n, regulation)``. The compiled kernel
            cannot call it: when given, the run is delegated to the reference simulator
            (slow). Use ``stop_on_regulation`` instead.
        stop_on_regulation: In-kernel early stop: after the point at which this task
            (index) is found regulated.
    """
    if stop is not None:
        if stop_on_regulation is not None:
            raise SotseqError("give either stop or stop_on_regulation, not both")
        return simulate(mission, schedule, dt, stop=stop)
    return fast_model(mission).simulate(schedule, dt, stop_on_regulation=stop_on_regulation)
