"""The best shape of eq. (5) for a joint task alone on its joints: a finishing move.

A joint task e = q_J − q* acting alone on its joints converges along a straight line:
ė* = −λ(‖e‖) e keeps the direction of e, so its error norm follows the 1-D law

    ‖e‖_{n+1} = ‖e‖_n − dt h(t_n) λ(‖e‖_n) ‖e‖_n,

h the entry ramp (:mod:`sotseq.control.transition`), λ eq. (5). The joints' velocity
limits (11) and acceleration limits cap h λ(‖e‖) ‖e‖ at v = min_j v_j ‖e‖/|e_j| and its
change per step at a dt (same scaling), over the direction of e at the entry.
:func:`best_shape` finds (λI, λF, β) that regulate the task soonest under those caps
(SciPy's differential evolution over λI, λF and log β within problem (7)'s bounds); the
velocity cap is also checked between the steps' errors, as the dt/5 verification sees
the law. The search tries it among its finishing moves
(:func:`sotseq.optimization.moves.shape_joint_tasks`): its coordinate moves scale eq.
(5)'s parameters one at a time and keep a move only if every constraint holds, so a shape
that needs λI lower and the high-gain region wider at once is out of their reach (on the
fridge, ``close_left_gripper`` stopped at 1.33× its best time this way).
:func:`shape_ratios` compares a run's joint tasks with their best shapes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import differential_evolution

from sotseq.control.gain import compiled_gain
from sotseq.mission.model import Mission
from sotseq.simulation.result import SimulationResult

__all__ = ["JointLaw", "best_shape", "joint_caps", "joint_law", "regulation_time"]

#: A time longer than any the search could want [s]: the law never regulates.
_NEVER = 1e3
#: The velocity cap is checked at this many points of each step's error interval: the
#: points of a run at dt/5 see the law between those at dt.
_SUBSAMPLES = 5


@njit(cache=True)
def _time(li, lf, log_beta, e0, eps, v, a, dt, tau, horizon):  # type: ignore[no-untyped-def]
    """Time from the entry to ‖e‖ ≤ ε of the 1-D law, or _NEVER + overshoot [s].

    Interpolated inside the step, as the simulators' regulation instants.
    """
    beta = 10.0**log_beta
    e, t, prev = e0, 0.0, 0.0
    while e > eps:
        h = 1.0
        if tau > 0.0:
            u = min(max(t / tau, 0.0), 1.0)
            h = u * u * (3.0 - 2.0 * u)
        speed = h * compiled_gain(li, lf, beta, e) * e
        over = max(speed - v, abs(speed - prev) - a * dt, 0.0)
        for j in range(1, _SUBSAMPLES):  # the law between the points (what dt/5 sees)
            inner = e - dt * speed * j / _SUBSAMPLES
            over = max(over, h * compiled_gain(li, lf, beta, inner) * inner - v)
        if over > 1e-12 or not math.isfinite(speed):
            return _NEVER + over + t
        if e - dt * speed <= eps:  # regulated inside this step, as the simulators read it
            return t + (e - eps) / speed
        prev = speed
        e -= dt * speed
        t += dt
        if t > horizon:
            return _NEVER
    return t


def regulation_time(
    gains: tuple[float, float, float],
    e0: float,
    eps: float,
    v: float,
    a: float,
    dt: float,
    tau: float,
) -> float:
    """Time from the entry to regulation of the 1-D law with these gains [s].

    inf if it never regulates within the caps.
    """
    li, lf, beta = gains
    t = _time(li, lf, math.log10(beta), e0, eps, v, a, dt, tau, 100.0)
    return math.inf if t >= _NEVER else t


@functools.lru_cache(maxsize=256)
def best_shape(
    e0: float,
    eps: float,
    v: float,
    a: float,
    dt: float,
    tau: float,
    gain_bounds: tuple[float, float],
    beta_bounds: tuple[float, float],
) -> tuple[float, float, float] | None:
    """(λI, λF, β) that regulate the 1-D law soonest within the caps, None if none does.

    Deterministic (seed 0); about 0.1 s. The arguments are those of
    :func:`regulation_time`, then the bounds of the gains and of β.
    """
    if not (e0 > eps and v > 0.0 and math.isfinite(v)):
        return None
    horizon = 20.0 * e0 / v + 4.0 * tau + 1.0
    bounds = [gain_bounds, gain_bounds, (math.log10(beta_bounds[0]), math.log10(beta_bounds[1]))]
    fit = differential_evolution(
        lambda p: _time(p[0], p[1], p[2], e0, eps, v, a, dt, tau, horizon),
        bounds=bounds,
        seed=0,
        tol=1e-8,
        maxiter=300,
        polish=False,
    )
    if fit.fun >= _NEVER:
        return None
    li, lf, log_beta = (float(p) for p in fit.x)
    return li, lf, float(10.0**log_beta)


def joint_caps(e: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[float, float]:
    """The caps (v, a) of ‖e‖'s 1-D law from per-joint limits, along the direction of e."""
    norm = float(np.linalg.norm(e))
    moving = np.abs(e) > 1e-12 * max(norm, 1e-300)
    if not np.any(moving):
        return math.inf, math.inf
    ratio = norm / np.abs(e[moving])
    return float(np.min(v[moving] * ratio)), float(np.min(a[moving] * ratio))


@dataclass(frozen=True)
class JointLaw:
    """A joint task's 1-D law as it enters in a run: its error, caps and timing.

    Attributes:
        law: ‖e‖ at the entry (rounded up to 1e-4 rad, so that a few 1-D studies are
            cached), and ε.
        caps: Velocity and acceleration caps of ‖e‖ (:func:`joint_caps`).
        timing: dt and the entry ramp τ.
    """

    law: tuple[float, float]
    caps: tuple[float, float]
    timing: tuple[float, float]

    def time(self, gains: tuple[float, float, float], fraction: float = 1.0) -> float:
        """Entry to regulation with these gains, under ``fraction`` of the caps [s]."""
        v, a = (c * fraction for c in self.caps)
        return regulation_time(gains, *self.law, v, a, *self.timing)

    def best(
        self,
        gain_bounds: tuple[float, float],
        beta_bounds: tuple[float, float],
        fraction: float = 1.0,
    ) -> tuple[float, float, float] | None:
        """:func:`best_shape` under ``fraction`` of the caps."""
        v, a = (c * fraction for c in self.caps)
        return best_shape(*self.law, v, a, *self.timing, gain_bounds, beta_bounds)


def joint_law(mission: Mission, run: SimulationResult, task: int) -> JointLaw | None:
    """The 1-D law of joint task ``task`` from its entry in ``run``; None for another task.

    None as well when the mission has no velocity limits or the task never enters.
    """
    spec = mission.tasks[task]
    scale = mission.constraints.velocity_scale
    n0 = int(run.entry_index[task])
    if spec.type != "joints" or scale is None or n0 >= run.t.size:
        return None
    joints = [mission.robot.joint_index(j) for j in spec.params["joints"]]
    e = run.q[n0, joints] - np.asarray(spec.params["target"], dtype=float)
    acc = mission.constraints.acceleration_limits
    a = np.asarray(acc, dtype=float)[joints] if acc is not None else np.full(len(joints), np.inf)
    caps = joint_caps(e, scale * mission.robot.velocity_limits[joints], a)
    e0 = float(np.ceil(np.linalg.norm(e) * 1e4) / 1e4)
    return JointLaw((e0, float(spec.tolerance)), caps, (float(mission.dt), float(spec.transition)))


def shape_ratios(mission: Mission, run: SimulationResult) -> dict[str, tuple[float, float]]:
    """Each joint task's time from entry to regulation in ``run`` and its best eq. (5) time.

    The best time is that of :func:`best_shape` within problem (7)'s bounds (λ·dt ≤ 0.1),
    from the task's error at its entry in the run; tasks never regulated are left out.
    """
    from sotseq.optimization.build import BETA_BOUNDS, GAIN_BOUNDS, gain_bound

    gains = (GAIN_BOUNDS[0], gain_bound(mission.dt))
    out = {}
    for k, name in enumerate(mission.task_names):
        law = joint_law(mission, run, k)
        shape = law.best(gains, BETA_BOUNDS) if law is not None else None
        taken = float(run.regulation[k] - run.schedule.entry[k])
        if law is not None and shape is not None and math.isfinite(taken):
            out[name] = (taken, law.time(shape))
    return out
